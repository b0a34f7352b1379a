"""Resizing onto the stored grid (docs/labels.md section 1): area for images, nearest for everything else."""
from __future__ import annotations

import cv2
import numpy as np

from .camera import Camera


def stored_size(native_hw: tuple[int, int], long_side: int | None) -> tuple[int, int]:
    """(H, W) of the stored grid: long side scaled to `long_side` (never upscaled); None keeps native."""
    h, w = native_hw
    if long_side is None or max(h, w) <= long_side:
        return h, w
    scale = long_side / max(h, w)
    return max(1, round(h * scale)), max(1, round(w * scale))


def resize_nearest(array: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resample of (H0, W0[, C]) to hw, pixel-centre aligned (never blends)."""
    if array.shape[:2] == tuple(hw):
        return array
    if array.ndim == 3 and array.shape[2] > 4:
        raise ValueError(f"resize_nearest takes at most 4 channels, got {array.shape}")
    return cv2.resize(array, (hw[1], hw[0]), interpolation=cv2.INTER_NEAREST_EXACT)


def resize_image(image: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """Area-interpolated resize of an (H0, W0, 3) uint8 image to hw (linear when enlarging)."""
    if image.shape[:2] == tuple(hw):
        return image
    shrinking = hw[0] <= image.shape[0] and hw[1] <= image.shape[1]
    return cv2.resize(image, (hw[1], hw[0]), interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)


def resize_sample_arrays(image, depth, K, *, hw, normals=None, classes=None):
    """Bring one sample's native arrays onto the stored grid hw.

    image (H0, W0, 3) u8; depth (H0, W0) f32; K (3, 3); normals (H0, W0, 3) | None; classes (H0, W0) u8 | None.
    Returns dict image, depth, K, normals, classes on hw (normals renormalised by the label ops later).
    """
    native = image.shape[:2]
    return {
        "image": resize_image(image, hw),
        "depth": resize_nearest(depth, hw),
        "K": Camera(K, native).resized(hw).K,
        "normals": None if normals is None else resize_nearest(normals, hw),
        "classes": None if classes is None else resize_nearest(classes, hw),
    }
