"""ShardWriter: atomic, self-describing, checksummed; a failed write leaves nothing behind."""
import errno
import json
import subprocess

import h5py
import numpy as np
import pytest

from labelgen.errors import LabelgenError
from labelgen.fields import FIELDS
from labelgen.files.digest import file_sha256
from labelgen.shards.schema import SCHEMA_VERSION
from labelgen.shards.writer import ShardWriter


def _write(path, samples, **kwargs) -> str:
    with ShardWriter(path, {"spec": {"eps": 0.2}}, **kwargs) as writer:
        for sample in samples:
            writer.add(sample)
        return writer.commit()


def test_commit_renames_atomically_and_returns_the_file_sha256(tmp_path, samples):
    path = tmp_path / "shards" / "shard-00000.h5"
    digest = _write(path, samples[:2])
    assert digest == file_sha256(path)
    assert sorted(p.name for p in path.parent.iterdir()) == ["shard-00000.h5"]   # no temp file left
    with h5py.File(path) as handle:
        assert handle.attrs["schema_version"] == SCHEMA_VERSION and handle.attrs["num_samples"] == 2
        assert json.loads(handle.attrs["sample_names"]) == ["0001/img0", "0001/img1"]
        assert set(json.loads(handle.attrs["contract"])) == set(FIELDS)
        group = handle["samples/00000"]
        assert {"image", "depth", "depth_coarse", "normal", "flags", "stability", "keypoints"} <= set(group)
        for name in group:   # every dataset carries a Fletcher-32 checksum per chunk
            assert group[name].fletcher32, name
        assert group["depth"].chunks == (60, 80)


def test_an_exception_inside_the_writer_leaves_no_file(tmp_path, samples):
    path = tmp_path / "shard.h5"
    with pytest.raises(KeyError), ShardWriter(path, {}) as writer:
        writer.add(samples[0])
        writer.add({"name": "broken"})
    assert list(tmp_path.iterdir()) == []


def test_semantic_pixels_are_counted(tmp_path, samples):
    with ShardWriter(tmp_path / "s.h5", {}) as writer:
        writer.add(samples[0])
        expected = int((samples[0]["semantic"] != 255).sum())
        assert writer.semantic_pixels == expected > 0
        writer.commit()


def test_a_full_disk_at_commit_is_a_clean_error_naming_the_folder(tmp_path, samples, monkeypatch):
    real_open = open

    def full_disk(path, mode="r", *args, **kwargs):
        if "shard" in str(path) and "w" in mode:
            handle = real_open(path, mode, *args, **kwargs)
            handle.close()
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_open(path, mode, *args, **kwargs)

    monkeypatch.setattr("builtins.open", full_disk)
    with pytest.raises(LabelgenError, match="No space left") as err:
        _write(tmp_path / "shard-00000.h5", samples[:2])
    assert err.value.kind == "disk_full" and err.value.path == str(tmp_path)
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []


def test_a_really_full_tmpfs_never_crashes_the_process(tmp_path, samples):
    """Issue: HDF5 writing straight to a full disk crashed with SIGSEGV in ObjectID.__dealloc__."""
    mount = tmp_path / "tiny"
    mount.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)], check=False,
                             capture_output=True)
    if mounted.returncode:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        big = [dict(samples[0], name=f"s{k}", image=np.random.default_rng(k).integers(0, 255, (60, 80, 3), np.uint8),
                    depth=np.random.default_rng(k).uniform(1, 5, (60, 80)).astype(np.float32)) for k in range(60)]
        with pytest.raises(LabelgenError) as err:
            _write(mount / "shard-00000.h5", big)
        assert err.value.kind == "disk_full"
        assert list(mount.iterdir()) == []
    finally:
        subprocess.run(["umount", str(mount)], check=True)


def test_the_same_samples_give_the_same_bytes_however_long_datasets_live(tmp_path, samples, monkeypatch):
    """Chunks are placed when they are written, not when the Dataset object happens to be freed (a garbage
    collection in a worker): a writer whose datasets all stay referenced writes the same file."""
    plain = _write(tmp_path / "a.h5", samples[:2])
    held = []
    create = h5py.Group.create_dataset

    def holding(self, *args, **kwargs):
        dataset = create(self, *args, **kwargs)
        held.append(dataset)
        return dataset

    monkeypatch.setattr(h5py.Group, "create_dataset", holding)
    assert _write(tmp_path / "b.h5", samples[:2]) == plain
    assert held
