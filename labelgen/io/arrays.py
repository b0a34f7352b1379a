"""Plain numeric .npy / .npz arrays, loaded without pickle, their shape checked from the header first."""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
from numpy.lib import format as npy_format

from ..errors import InputError
from .policy import check_pixels, input_file

ZIP_MAGIC = b"PK\x03\x04"
NPY_HEADER_READERS = {(1, 0): npy_format.read_array_header_1_0, (2, 0): npy_format.read_array_header_2_0}
MAX_CHANNELS = 4    # a trailing axis up to this size holds channels, not pixels


def _unreadable(path, what: str, err) -> InputError:
    return InputError(f"cannot read {what} array: {err}", path=path, kind=f"unreadable_{what}",
                      hint="arrays must be plain numeric .npy/.npz (no object arrays)")


def _npy_header(handle) -> tuple[tuple[int, ...], np.dtype]:
    version = npy_format.read_magic(handle)
    if version not in NPY_HEADER_READERS:
        raise ValueError(f"unsupported .npy format version {version}")
    shape, _, dtype = NPY_HEADER_READERS[version](handle)
    return tuple(int(n) for n in shape), dtype


def _npz_member(archive: zipfile.ZipFile, names: tuple[str, ...], path, what: str) -> str:
    members = [name.removesuffix(".npy") for name in archive.namelist()]
    found = [name for name in names if name in members] or (members if len(members) == 1 else [])
    if not found:
        raise InputError(f"npz has arrays {members}; expected one named {' or '.join(names)}", path=path,
                         kind=f"unreadable_{what}")
    return found[0]


def array_header(path, *, names: tuple[str, ...], what: str) -> tuple[str | None, tuple[int, ...], np.dtype]:
    """(npz member or None for .npy, shape, dtype) of the array read_array would load, from its header alone
    (an npz member's header is the first bytes of its possibly compressed stream)."""
    path = input_file(path, what=f"{what} file", missing_kind=f"missing_{what}")
    try:
        with open(path, "rb") as handle:
            is_zip = handle.read(4) == ZIP_MAGIC
            if not is_zip:
                handle.seek(0)
                return (None, *_npy_header(handle))
        with zipfile.ZipFile(path) as archive:
            member = _npz_member(archive, names, path, what)
            with archive.open(f"{member}.npy") as handle:
                return (member, *_npy_header(handle))
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError) as err:
        raise _unreadable(path, what, err) from None


def grid_shape(shape: tuple[int, ...]) -> tuple[int, ...]:
    """The pixel axes of an array shape: without a trailing channel axis (size <= 4, on 3-D and up)."""
    return shape[:-1] if len(shape) >= 3 and shape[-1] <= MAX_CHANNELS else shape


def read_array(path, *, names: tuple[str, ...], what: str) -> np.ndarray:
    """The array in a .npy file, or the .npz member called one of `names` (or its only member).

    `what` ("depth", "normals") names the input in errors: kinds "missing_<what>", "unreadable_<what>",
    "too_many_pixels" (checked on the header, before loading).
    """
    path = Path(path)
    member, shape, _ = array_header(path, names=names, what=what)
    check_pixels(grid_shape(shape), path=path, what=f"{what} array")
    try:
        if member is None:
            return np.load(path, allow_pickle=False)
        with np.load(path, allow_pickle=False) as archive:
            return archive[member]
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as err:
        raise _unreadable(path, what, err) from None
