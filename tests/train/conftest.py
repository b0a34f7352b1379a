"""Fixtures shared by the training tests."""
import pytest

from labelgen.fields import STABILITY_VALID
from labelgen.shards.index import write_dataset

from .test_cli import _sample

KEYS = ("name", "image", "depth", "K", "pose", "normal", "normal_valid", "semantic", "stability", STABILITY_VALID,
        "keypoints", "keypoint_scores")


@pytest.fixture(scope="module")
def ddp_data(tmp_path_factory):
    """A real labelgen output on disk (for `labelgen train` subprocesses): 8 plane samples in 2 shards and 8
    pairs, so 2 global batches of 4 per epoch."""
    out = tmp_path_factory.mktemp("ddp") / "out"
    samples = [{k: v for k, v in _sample(f"s/{i}", i).items() if k in KEYS} for i in range(8)]
    write_dataset(out, samples, shard_size=4, pairs=[(f"s/{i}", f"s/{(i + 1) % 8}", 0.9) for i in range(8)])
    return out
