"""Random homographies (SuperPoint's sample_homography, simplified): the warps of homographic adaptation
(ops/keypoint_warps.py) and the trainer's synthetic pairs (train/data/pair_dataset.py).

Conventions: xy are pixel coordinates with pixel centres at integers (OpenCV), x = column.
"""
from __future__ import annotations

import cv2
import numpy as np


def sample_homography(rng: np.random.Generator, hw: tuple[int, int], *, max_rotation_deg: float = 25.0,
                      scale_range: tuple[float, float] = (0.8, 1.25), max_perspective: float = 0.1,
                      max_translation: float = 0.1) -> np.ndarray:
    """A random homography (3, 3) f64 mapping xy of an (H, W) image to xy of its warp.

    Rotation and log-uniform scale about the image centre, then a translation, then a perspective
    jitter of the four corners; the identity when every range is zero.
    """
    h, w = hw
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    angle = np.deg2rad(rng.uniform(-max_rotation_deg, max_rotation_deg))
    scale = np.exp(rng.uniform(np.log(scale_range[0]), np.log(scale_range[1])))
    rot = scale * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    shift = rng.uniform(-max_translation, max_translation, 2) * (w, h)
    corners = image_corners(h, w)
    moved = (corners - centre) @ rot.T + centre + shift
    moved += rng.uniform(-max_perspective, max_perspective, (4, 2)) * (w, h)
    return cv2.getPerspectiveTransform(corners.astype(np.float32), moved.astype(np.float32))


def image_corners(h: int, w: int) -> np.ndarray:
    """(4, 2) f64 xy of the corner pixel centres of an (H, W) image, clockwise from the top left."""
    return np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64)
