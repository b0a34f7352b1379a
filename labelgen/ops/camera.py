"""Pinhole intrinsics on a pixel grid, carried exactly through resizes, crops and mirrors.

Pixel convention: centres at integer xy (OpenCV). Resizing an H0 x W0 grid to H x W maps x to (x + 0.5) sx - 0.5
with sx = W / W0 (likewise y), the mapping cv2.resize and INTER_NEAREST_EXACT apply (docs/labels.md section 1);
so fx' = sx fx and cx' = (cx + 0.5) sx - 0.5.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def grid_map(from_hw: tuple[int, int], to_hw: tuple[int, int]) -> np.ndarray:
    """(3, 3) float64 map of pixel xy on an image's from_hw grid onto its to_hw grid."""
    sx, sy = to_hw[1] / from_hw[1], to_hw[0] / from_hw[0]
    return np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])


def grid_points(xy: np.ndarray, from_hw: tuple[int, int], to_hw: tuple[int, int]) -> np.ndarray:
    """Points (N, 2) on the from_hw grid carried onto the to_hw grid; (N, 2) float64."""
    sx, sy = to_hw[1] / from_hw[1], to_hw[0] / from_hw[0]
    return (np.asarray(xy, np.float64) + 0.5) * (sx, sy) - 0.5


@dataclass(frozen=True)
class Camera:
    """Intrinsics K (3, 3) float64 of an image on an H x W pixel grid `hw`."""

    K: np.ndarray
    hw: tuple[int, int]

    def __post_init__(self):
        object.__setattr__(self, "K", np.asarray(self.K, np.float64))
        object.__setattr__(self, "hw", (int(self.hw[0]), int(self.hw[1])))

    def resized(self, hw: tuple[int, int]) -> Camera:
        """The same image resampled onto an hw grid."""
        return Camera(grid_map(self.hw, hw) @ self.K, hw)

    def cropped(self, x0: int, y0: int, hw: tuple[int, int]) -> Camera:
        """The hw window whose top-left pixel is (x0, y0); it may reach past the image (padding)."""
        K = self.K.copy()
        K[0, 2] -= x0
        K[1, 2] -= y0
        return Camera(K, hw)

    def subsampled(self, stride: int) -> Camera:
        """Every stride-th pixel from stride // 2 on (shards.coarse.coarse_grid): x = stride x' + stride // 2."""
        K = self.K.copy()
        K[:2, 2] -= stride // 2
        K[:2] /= stride
        first = stride // 2
        return Camera(K, (len(range(first, self.hw[0], stride)), len(range(first, self.hw[1], stride))))

    def flipped(self) -> Camera:
        """The image mirrored left-right: cx' = W - 1 - cx."""
        K = self.K.copy()
        K[0, 2] = self.hw[1] - 1 - K[0, 2]
        return Camera(K, self.hw)
