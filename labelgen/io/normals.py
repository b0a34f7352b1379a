"""Normal-map inputs: MoGe folders, MoGe-encoded PNGs, npy/npz float arrays (H x W x 3, camera frame).

Each format is one NormalFormat entry in NORMAL_FORMATS (its reader and the suffix a folder input finds it by).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError, ShapeError
from . import moge
from .arrays import read_array


def _read_array_normals(path: Path) -> np.ndarray:
    """Float arrays already in the spec's convention (npz member "normal", "normals" or the only one)."""
    data = read_array(path, names=("normal", "normals"), what="normals")
    real = np.issubdtype(data.dtype, np.integer) or np.issubdtype(data.dtype, np.floating)
    if data.ndim != 3 or data.shape[2] != 3 or not real:
        raise ShapeError(f"normals must be an H x W x 3 array of real numbers, got {data.dtype} {data.shape}",
                         path=path)
    return moge.unit_normals(data)


@dataclass(frozen=True)
class NormalFormat:
    """One normal-map format. read: path -> float32 (H, W, 3) unit normals (0 = invalid); suffix: how a folder
    input finds it (ROOT/normals/<stem><suffix>), None when it does not; folder: the path is a folder (MoGe)."""

    read: Callable[[Path], np.ndarray]
    suffix: str | None = None
    folder: bool = False


# "moge": a MoGe-2 folder (normal.png masked by mask.png); "png": a MoGe-encoded PNG.
# A folder input tries the suffixes in this order.
NORMAL_FORMATS = {
    "npy": NormalFormat(_read_array_normals, ".npy"),
    "npz": NormalFormat(_read_array_normals, ".npz"),
    "png": NormalFormat(moge.read_normal_png, ".png"),
    "moge": NormalFormat(moge.read_moge_normals, folder=True),
}


def read_normals(path, normal_format: str) -> np.ndarray:
    """float32 (H, W, 3) unit normals in the spec's camera frame (towards the camera), (0, 0, 0) = invalid,
    from `path` in `normal_format` (a NORMAL_FORMATS key)."""
    path = Path(path)
    try:
        fmt = NORMAL_FORMATS[normal_format]
    except (KeyError, TypeError):
        raise InputError(f"unknown normals format {normal_format!r}; use one of {list(NORMAL_FORMATS)}", path=path,
                         kind="bad_manifest") from None
    return fmt.read(path)
