"""Hostile files for the fault tests, built small: headers that claim huge grids, FIFOs, deep JSON."""
from __future__ import annotations

import io
import os
import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np
from numpy.lib import format as npy_format


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def bomb_png(path: Path, hw: tuple[int, int]) -> Path:
    """A valid 1-bit grey PNG of hw pixels, all black: kilobytes on disk, hw[0] * hw[1] * 3 bytes decoded."""
    h, w = hw
    row = b"\0" + bytes((w + 7) // 8)
    packer = zlib.compressobj(9)
    data = b"".join(packer.compress(row) for _ in range(h)) + packer.flush()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 1, 0, 0, 0, 0))
                     + _png_chunk(b"IDAT", data) + _png_chunk(b"IEND", b""))
    return path


def _npy_header(shape, dtype) -> bytes:
    buffer = io.BytesIO()
    npy_format.write_array_header_1_0(buffer, {"descr": npy_format.dtype_to_descr(np.dtype(dtype)),
                                               "fortran_order": False, "shape": tuple(shape)})
    return buffer.getvalue()  # magic string, then the header dict


def npy_header_only(path: Path, shape, dtype=np.float32) -> Path:
    """A .npy (or, for a .npz path, an npz member "depth") whose header claims `shape` but holds no data."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".npz":
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("depth.npy", _npy_header(shape, dtype))
    else:
        path.write_bytes(_npy_header(shape, dtype))
    return path


def exr_header_only(path: Path, hw: tuple[int, int]) -> Path:
    """An EXR magic + header whose dataWindow claims hw pixels, with no pixel data."""
    h, w = hw
    window = struct.pack("<4i", 0, 0, w - 1, h - 1)
    attribute = b"dataWindow\0box2i\0" + struct.pack("<i", len(window)) + window
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"\x76\x2f\x31\x01" + struct.pack("<i", 2) + attribute + b"\0")
    return path


UNREGISTERED_H5_FILTER = 32099   # an id in the registered-filter range that no HDF5 plugin claims


def h5_with_missing_filter(path: Path, depth: np.ndarray) -> Path:
    """An HDF5 file whose dataset "depth" needs filter UNREGISTERED_H5_FILTER: written with lzf (h5py's own,
    id 32000), then that id patched in its filter pipeline message. The chunks hold lzf data that no one reads."""
    import h5py

    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as handle:
        handle.create_dataset("depth", data=depth, compression="lzf", chunks=depth.shape)
    data = bytearray(path.read_bytes())
    at = data.index(struct.pack("<H", 32000))  # the only occurrence in a file this small (checked by its test)
    data[at:at + 2] = struct.pack("<H", UNREGISTERED_H5_FILTER)
    path.write_bytes(bytes(data))
    return path


def fifo(path: Path) -> Path:
    """A named pipe at `path`: opening it for reading blocks until a writer appears, which none will."""
    path.parent.mkdir(parents=True, exist_ok=True)
    os.mkfifo(path)
    return path


def deep_json(levels: int) -> str:
    """A JSON document nested `levels` deep: [[[...]]]."""
    return "[" * levels + "]" * levels
