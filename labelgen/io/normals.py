"""Normal-map inputs: MoGe folders, MoGe-encoded PNGs, npy/npz float arrays (H x W x 3, camera frame)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError, ShapeError
from . import moge
from .arrays import read_array

NORMAL_FORMATS = ("moge", "png", "npy", "npz")


def read_normals(path, normal_format: str) -> np.ndarray:
    """float32 (H, W, 3) unit normals in the spec's camera frame (towards the camera), (0, 0, 0) = invalid.

    "moge": a MoGe-2 folder (normal.png masked by mask.png); "png": a MoGe-encoded PNG;
    "npy"/"npz": float arrays already in the spec's convention (npz member "normal", "normals" or the only one).
    """
    path = Path(path)
    if normal_format == "moge":
        return moge.read_moge_normals(path)
    if normal_format == "png":
        return moge.read_normal_png(path)
    if normal_format in ("npy", "npz"):
        data = read_array(path, names=("normal", "normals"), what="normals")
        real = np.issubdtype(data.dtype, np.integer) or np.issubdtype(data.dtype, np.floating)
        if data.ndim != 3 or data.shape[2] != 3 or not real:
            raise ShapeError(f"normals must be an H x W x 3 array of real numbers, got {data.dtype} {data.shape}",
                             path=path)
        return moge.unit_normals(data)
    raise InputError(f"unknown normals format {normal_format!r}; use one of {list(NORMAL_FORMATS)}", path=path,
                     kind="bad_manifest")
