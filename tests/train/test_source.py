"""The dataset interface the trainer reads (labelgen.train.data.source): both implementations have it, and a
wrong object is refused with a ConfigError before any item is read."""
import numpy as np
import pytest

import labelgen
from labelgen.errors import ConfigError
from labelgen.shards.reader import open_dataset
from labelgen.train import PairDataset, ShardDataset
from labelgen.train.data.source import InMemoryDataset, PairedDataset, SampleDataset

from .conftest import KEYS
from .test_cli import _sample


def test_the_shard_reader_and_the_in_memory_dataset_have_the_interface(ddp_data):
    samples = [{k: v for k, v in _sample(f"s/{i}", i).items() if k in KEYS} for i in range(2)]
    for dataset in (open_dataset(ddp_data), InMemoryDataset(samples, [("s/0", "s/1", 0.9)])):
        assert isinstance(dataset, SampleDataset) and isinstance(dataset, PairedDataset)
        assert dataset.has_semantic_labels() is True
        assert len(PairDataset(dataset, crop=(16, 16), grid=(4, 4))) >= 1
        assert len(ShardDataset(dataset, crop=(16, 16))) == len(dataset)


def test_in_memory_semantic_labels_are_those_of_its_samples():
    sample = _sample("s/0", 0)
    unlabelled = {**sample, "semantic": np.full_like(sample["semantic"], 255)}
    assert InMemoryDataset([sample, unlabelled]).has_semantic_labels() is True
    assert InMemoryDataset([unlabelled]).has_semantic_labels() is False


class Views:
    """Only what ShardDataset reads (no names, pairs or geometry)."""

    def __init__(self, sample):
        self.sample = sample

    def __len__(self):
        return 1

    def shape_of(self, key):
        return self.sample["depth"].shape

    def read(self, key, window=None):
        return InMemoryDataset([self.sample]).read(0, window)


def test_single_views_need_no_pairs_but_pairs_need_the_paired_interface():
    views = Views(_sample("s/0", 0))
    assert ShardDataset(views, crop=(16, 16))[0]["name"] == "s/0"
    with pytest.raises(ConfigError, match="a Views is not a labelgen dataset.*PairedDataset"):
        PairDataset(views, crop=(16, 16))


@pytest.mark.parametrize("wrong", [object(), [_sample("s/0", 0)], {"s/0": _sample("s/0", 0)}])
def test_a_wrong_object_is_refused_with_a_config_error(wrong):
    for make in (ShardDataset, PairDataset):
        with pytest.raises(ConfigError, match=f"a {type(wrong).__name__} is not a labelgen dataset"):
            make(wrong)


def test_a_path_that_opens_a_wrong_object_is_refused_naming_the_path(monkeypatch, tmp_path):
    monkeypatch.setattr(labelgen, "open_dataset", lambda path: [_sample("s/0", 0)], raising=False)
    with pytest.raises(ConfigError) as caught:
        PairDataset(tmp_path)
    assert caught.value.path == str(tmp_path) and "a list is not a labelgen dataset" in str(caught.value)
