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


def fifo(path: Path) -> Path:
    """A named pipe at `path`: opening it for reading blocks until a writer appears, which none will."""
    path.parent.mkdir(parents=True, exist_ok=True)
    os.mkfifo(path)
    return path


def deep_json(levels: int) -> str:
    """A JSON document nested `levels` deep: [[[...]]]."""
    return "[" * levels + "]" * levels
