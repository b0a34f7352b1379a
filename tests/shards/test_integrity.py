"""Integrity on read: a changed byte in a chunk, a corrupt attribute, or a shard copied over another is an
error naming the shard and the sample, never silent garbage."""
import json
import shutil

import h5py
import numpy as np
import pytest

import labelgen
from labelgen.errors import SchemaError
from labelgen.files.digest import file_sha256
from labelgen.shards.index import write_dataset
from labelgen.shards.verify import verify_dataset


def _flip_byte_in_chunk(path, dataset: str, chunk: int = 0) -> None:
    """XOR one byte in the middle of a stored (compressed) chunk of `dataset`, in place."""
    with h5py.File(path, "r") as handle:
        info = handle[dataset].id.get_chunk_info(chunk)
    with open(path, "r+b") as f:
        f.seek(info.byte_offset + info.size // 2)
        byte = f.read(1)
        f.seek(-1, 1)
        f.write(bytes([byte[0] ^ 0x5A]))


@pytest.mark.parametrize("dataset", ["depth", "flags", "stability", "image", "keypoints", "depth_coarse"])
def test_a_flipped_byte_in_a_chunk_fails_the_read_naming_shard_and_sample(tmp_path, samples, dataset):
    write_dataset(tmp_path, samples[:2], shard_size=2)
    shard = tmp_path / "shards/shard-00000.h5"
    _flip_byte_in_chunk(shard, f"samples/00001/{dataset}")
    ds = labelgen.open_dataset(tmp_path)
    ds.read(0)  # the other sample is intact
    with pytest.raises(SchemaError, match="0001/img1") as err:
        ds.read_geometry(1, stride=8) if dataset == "depth_coarse" else ds.read(1)
    assert err.value.kind == "corrupt_shard" and str(shard) in str(err.value.path)
    problems = verify_dataset(tmp_path, deep=True)
    assert problems and "sha256" in problems[0]


def test_deep_verify_names_the_sample_of_a_bad_chunk(tmp_path, samples):
    index = write_dataset(tmp_path, samples[:2], shard_size=2)
    shard = tmp_path / "shards/shard-00000.h5"
    _flip_byte_in_chunk(shard, "samples/00000/depth")
    index["shards"][0]["sha256"] = file_sha256(shard)   # checksum updated: only chunks tell
    from labelgen.files.atomic import write_json_atomic

    write_json_atomic(tmp_path / "index.json", index)
    problems = verify_dataset(tmp_path, deep=True)
    assert any("0001/img0" in p and "depth" in p for p in problems)


def test_corrupt_sample_attributes_are_detected(tmp_path, samples):
    write_dataset(tmp_path, samples[:1])
    with h5py.File(tmp_path / "shards/shard-00000.h5", "r+") as handle:
        handle["samples/00000"].attrs["K"] = np.eye(3) * 2.0
    with pytest.raises(SchemaError, match="attributes") as err:
        labelgen.read_sample(tmp_path, 0)
    assert err.value.kind == "corrupt_shard"


def test_a_shard_copied_over_another_is_refused(tmp_path, samples):
    write_dataset(tmp_path, samples[:4], shard_size=2)
    shutil.copy(tmp_path / "shards/shard-00001.h5", tmp_path / "shards/shard-00000.h5")
    ds = labelgen.open_dataset(tmp_path)
    with pytest.raises(SchemaError, match="copied over another") as err:
        ds.read("0001/img0")
    assert "shard-00000.h5" in str(err.value.path)
    assert ds.read("0001/img2")["name"] == "0001/img2"


def test_a_shard_of_another_run_under_the_same_names_is_refused(tmp_path, samples):
    """Another run over the same scenes (another seed, spec or teacher) names its samples alike."""
    write_dataset(tmp_path / "a", samples[:4], shard_size=2)
    other = [dict(s, depth=s["depth"] * 2, image=255 - s["image"]) for s in samples[:4]]
    write_dataset(tmp_path / "b", other, shard_size=2)
    shutil.copy(tmp_path / "b/shards/shard-00001.h5", tmp_path / "a/shards/shard-00001.h5")
    ds = labelgen.open_dataset(tmp_path / "a")
    assert ds.read("0001/img0")["name"] == "0001/img0"
    with pytest.raises(SchemaError, match="another run") as err:
        ds.read("0001/img2")
    assert "shard-00001.h5" in str(err.value.path) and err.value.kind == "corrupt_shard"


def test_a_pair_index_of_another_run_is_refused(tmp_path, samples):
    write_dataset(tmp_path / "a", samples[:4], pairs=[("0001/img0", "0001/img1", 0.9)])
    write_dataset(tmp_path / "b", samples[:4], pairs=[("0001/img2", "0001/img3", 0.9)])
    shutil.copy(tmp_path / "b/pairs.npz", tmp_path / "a/pairs.npz")
    with pytest.raises(SchemaError, match="another run's pairs.npz") as err:
        len(labelgen.open_dataset(tmp_path / "a").pairs)
    assert str(err.value.path).endswith("pairs.npz")


def test_an_index_that_lost_a_shard_is_refused(tmp_path, samples):
    index = write_dataset(tmp_path, samples[:4], shard_size=2, pairs=[("0001/img0", "0001/img3", 0.9)])
    index["shards"].pop(0)
    (tmp_path / "index.json").write_text(json.dumps(index))
    with pytest.raises(SchemaError, match="says 4 samples but its shards list 2") as err:
        labelgen.open_dataset(tmp_path)
    assert err.value.kind == "bad_index"
    index["num_samples"] = 2  # edited along: the pairs still name the fourth sample
    del index["pairs_sha256"]
    (tmp_path / "index.json").write_text(json.dumps(index))
    with pytest.raises(SchemaError, match="names samples past the 2"):
        len(labelgen.open_dataset(tmp_path).pairs)
