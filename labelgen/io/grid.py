"""Bring auxiliary arrays onto the image grid and check camera matrices."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError, ShapeError

ASPECT_TOLERANCE = 0.01


def aspect_mismatch(shape_hw: tuple[int, int], image_hw: tuple[int, int]) -> float:
    """Relative difference of the width/height ratios of two grids (0 = same aspect)."""
    (h, w), (H, W) = shape_hw, image_hw
    return abs((w / h) / (W / H) - 1.0)


def check_aspect(shape_hw, image_hw, *, path, what: str) -> None:
    """Raise InputError kind "aspect_mismatch" when `what` at `path` can't be resampled onto the image grid."""
    if min(shape_hw) <= 0:
        raise ShapeError(f"{what} has an empty grid {tuple(shape_hw)}", path=path, kind="bad_shape")
    mismatch = aspect_mismatch(shape_hw, image_hw)
    if mismatch > ASPECT_TOLERANCE:
        raise InputError(
            f"{what} is {shape_hw[0]}x{shape_hw[1]} but the image is {image_hw[0]}x{image_hw[1]}: aspect ratios "
            f"differ by {100 * mismatch:.1f} % (> {100 * ASPECT_TOLERANCE:.0f} %)",
            path=path, kind="aspect_mismatch",
            hint=f"the {what} does not belong to this image, or was cropped; regenerate it from the image")


def resample_to_grid(array: np.ndarray, image_hw: tuple[int, int], *, path, what: str) -> np.ndarray:
    """Nearest-neighbour resample of an (h, w, ...) array onto the (H, W) image grid, after the aspect check."""
    h, w = array.shape[:2]
    H, W = image_hw
    if (h, w) == (H, W):
        return array
    check_aspect((h, w), image_hw, path=path, what=what)
    rows = np.minimum(((np.arange(H) + 0.5) * (h / H)).astype(np.int64), h - 1)
    cols = np.minimum(((np.arange(W) + 0.5) * (w / W)).astype(np.int64), w - 1)
    return array[rows[:, None], cols[None, :]]


def intrinsics_file(record, root: Path) -> Path | None:
    """The file a SampleRecord's K was read from (source "K": cameras.json or a fov.json; or the scene_info,
    both relative to the data root); None when the indexer did not record it."""
    name = record.source.get("K") or record.source.get("scene_info")
    return root / name if name else None


def validate_K(K, *, path=None, where: str = "K", source=None) -> np.ndarray:
    """K as float64 (3, 3); InputError kind "bad_intrinsics" unless finite 3x3 with fx, fy > 0, naming
    `source` (the file K was read from) when given, else `path`."""
    path = source or path
    try:
        arr = np.asarray(K, dtype=np.float64)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (3, 3):
        shape = None if arr is None else arr.shape
        raise InputError(f"{where} must be a 3x3 matrix of numbers, got shape {shape}", path=path,
                         kind="bad_intrinsics", hint="give K as [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]")
    if not np.isfinite(arr).all() or arr[0, 0] <= 0 or arr[1, 1] <= 0:
        raise InputError(f"{where} must be finite with fx, fy > 0, got {arr.tolist()}", path=path,
                         kind="bad_intrinsics",
                         hint=f"fix {where} in {source}" if source else "check where K came from (scene_info, "
                              "cameras.json or fov.json)")
    return arr


def validate_pose(pose, *, path=None, where: str = "pose") -> np.ndarray | None:
    """World-to-camera pose as float64 (4, 4), or None; InputError kind "bad_pose" if not finite 4x4."""
    if pose is None:
        return None
    try:
        arr = np.asarray(pose, dtype=np.float64)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (4, 4) or not np.isfinite(arr).all():
        raise InputError(f"{where} must be a finite 4x4 world-to-camera matrix or null", path=path, kind="bad_pose")
    return arr
