"""One atomic write: whole or nothing, fsync'd file and folder, unique temp names, no temp left on failure."""
import errno
import json
import os
import stat

import numpy as np
import pytest

from labelgen.files.atomic import (
    TMP_MARK,
    atomic_open,
    atomic_path,
    atomic_write,
    temp_name,
    write_json_atomic,
)


def test_writes_bytes_and_text_over_an_existing_file(tmp_path):
    path = tmp_path / "a.txt"
    atomic_write(path, b"old")
    atomic_write(path, "neu \u00e9")
    assert path.read_bytes() == "neu \u00e9".encode()
    write_json_atomic(tmp_path / "x.json", {"b": [1, 2], "a": None})
    assert json.loads((tmp_path / "x.json").read_text()) == {"b": [1, 2], "a": None}
    assert (tmp_path / "x.json").read_text().endswith("}\n")
    assert sorted(os.listdir(tmp_path)) == ["a.txt", "x.json"]


def test_handle_and_path_forms_for_writers_that_need_them(tmp_path):
    with atomic_open(tmp_path / "p.npz", "wb") as handle:
        np.savez(handle, i=np.arange(3))
    with np.load(tmp_path / "p.npz") as data:
        assert data["i"].tolist() == [0, 1, 2]
    with atomic_path(tmp_path / "q.bin") as tmp:
        assert TMP_MARK in tmp.name and tmp.parent == tmp_path and not (tmp_path / "q.bin").exists()
        tmp.write_bytes(b"q")
    assert (tmp_path / "q.bin").read_bytes() == b"q" and sorted(os.listdir(tmp_path)) == ["p.npz", "q.bin"]
    with pytest.raises(ValueError, match="mode"), atomic_open(tmp_path / "r", "ab"):
        pass


def test_temp_names_are_unique_and_carry_the_tag(tmp_path):
    names = {temp_name(tmp_path / "f", "run1").name for _ in range(100)}
    assert len(names) == 100 and all(n.startswith(f"f{TMP_MARK}run1-") for n in names)
    with atomic_path(tmp_path / "f") as first, atomic_path(tmp_path / "f") as second:
        assert first != second
        first.write_bytes(b"1")
        second.write_bytes(b"2")
    assert (tmp_path / "f").read_bytes() in (b"1", b"2") and os.listdir(tmp_path) == ["f"]


def test_a_failed_write_leaves_the_old_file_and_no_temp(tmp_path):
    path = tmp_path / "f"
    atomic_write(path, b"old")
    with pytest.raises(RuntimeError), atomic_open(path, "w") as handle:
        handle.write("half")
        raise RuntimeError("writer failed")

    def refuse():
        raise RuntimeError("not ours any more")

    with pytest.raises(RuntimeError, match="not ours"):
        atomic_write(path, b"new", before_rename=refuse)
    assert path.read_bytes() == b"old" and os.listdir(tmp_path) == ["f"]


def test_a_full_disk_surfaces_as_enospc_with_no_temp(tmp_path, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    atomic_write(tmp_path / "f", b"old")
    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError) as err:
        atomic_write(tmp_path / "f", b"new")
    assert err.value.errno == errno.ENOSPC
    assert (tmp_path / "f").read_bytes() == b"old" and os.listdir(tmp_path) == ["f"]


def test_fsyncs_the_file_before_the_rename_and_the_folder_after(tmp_path, monkeypatch):
    synced, real_fsync = [], os.fsync

    def record(fd):
        mode = os.fstat(fd).st_mode
        synced.append(("dir" if stat.S_ISDIR(mode) else "file", (tmp_path / "f").exists()))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", record)
    atomic_write(tmp_path / "f", b"data")
    assert synced == [("file", False), ("dir", True)]


def test_a_refused_write_s_error_names_the_file_being_written_not_its_temp(tmp_path):
    target = tmp_path / "m.jsonl"
    target.mkdir()   # the rename onto it fails; the temp file is gone by the time the caller sees the error
    with pytest.raises(OSError) as err:
        atomic_write(target, "x")
    assert err.value.filename == str(target) and err.value.filename2 is None
    assert TMP_MARK not in str(err.value)
