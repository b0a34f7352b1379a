"""Write a file whole or not at all: a unique temp file beside it, fsync, rename over it, fsync the folder.

    atomic_write(path, data)               bytes or str (UTF-8)
    with atomic_open(path, "wb") as f:     a handle for writers that take one (np.savez, json.dump, torch.save)
    with atomic_path(path) as tmp:         a temp path for writers that take a name (h5py, cv2.imwrite)

A reader sees the old file or the new one, never part of one, and after a crash the new one is on disk
once the call returned. A failed write (an exception, a full disk) removes its temp file and re-raises:
an OSError keeps its errno (ENOSPC for a full disk) for the caller to turn into its own error, and
names the file being written, not the temp file it was about. Temp names
hold TMP_MARK, so a killed process's leftovers can be found (labelgen.engine.ownership.temp_files).
"""
from __future__ import annotations

import contextlib
import json
import os
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

TMP_MARK = ".tmp-"


def temp_name(path: Path, tag: str = "") -> Path:
    """A unique temp file name beside `path`: NAME.tmp-[TAG-]RANDOM (tag: whose it is, e.g. a run id)."""
    return path.with_name(f"{path.name}{TMP_MARK}{tag}{'-' * bool(tag)}{uuid.uuid4().hex[:12]}")


def fsync_dir(folder) -> None:
    """Make a rename in `folder` durable."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path, *, tag: str = "", before_rename: Callable[[], None] | None = None) -> Iterator[Path]:
    """Yield a temp path beside `path` for the block to write; when the block ends, fsync that file, run
    before_rename() (which may raise to drop the write), rename it onto `path` and fsync the folder. On any
    exception the temp file is removed and `path` is untouched."""
    path = Path(path)
    tmp = temp_name(path, tag)
    try:
        yield tmp
        _fsync_file(tmp)
        if before_rename is not None:
            before_rename()
        os.replace(tmp, path)
    except BaseException as err:
        tmp.unlink(missing_ok=True)
        if isinstance(err, OSError) and err.filename is not None and os.fspath(err.filename) == os.fspath(tmp):
            err.filename, err.filename2 = os.fspath(path), None  # the temp file is gone: name the file written
        raise
    fsync_dir(path.parent)


@contextlib.contextmanager
def atomic_open(path, mode: str = "wb", *, encoding: str | None = None, tag: str = "",
                before_rename: Callable[[], None] | None = None) -> Iterator[IO]:
    """atomic_path, with the temp file opened in `mode` ("wb" or "w"; text is UTF-8 unless `encoding`)."""
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_open writes a new file: mode 'wb' or 'w', not {mode!r}")
    with atomic_path(path, tag=tag, before_rename=before_rename) as tmp, \
            open(tmp, mode, encoding=encoding or ("utf-8" if mode == "w" else None)) as handle:
        yield handle


def atomic_write(path, data: bytes | str, *, tag: str = "", before_rename: Callable[[], None] | None = None) -> None:
    """Write `data` (bytes, or str as UTF-8) to `path` atomically (atomic_path)."""
    with atomic_open(path, "wb", tag=tag, before_rename=before_rename) as handle:
        handle.write(data.encode("utf-8") if isinstance(data, str) else data)


def write_json_atomic(path, data) -> None:
    """`data` as indented JSON (one trailing newline) at `path`, atomically."""
    atomic_write(path, json.dumps(data, indent=1) + "\n")
