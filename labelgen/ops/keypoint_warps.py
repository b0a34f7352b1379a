"""The image-independent geometry of homographic adaptation for one (config, image size): the config's N
homographies, the region of each warp that sees the image, and how many warps see each pixel. Both keypoint
paths (keypoints, keypoints_torch) read it here, so they warp alike.

Conventions: xy are pixel coordinates with pixel centres at integers (OpenCV), x = column. A region is a
(K, 3) f64 array of half-planes ``a x + b y + c >= 0`` (keypoint_kernels).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from . import keypoint_kernels as kernels
from .homographies import image_corners, sample_homography
from .keypoint_config import KeypointConfig

# a warped image has a hard edge where the warp leaves the image; responses within this many pixels
# of it are dropped (response support radius + 1 for the 3x3 block over 3x3 Sobel of the defaults)
_EDGE_MARGIN = 3


def sample_homographies(config: KeypointConfig, hw: tuple[int, int]) -> np.ndarray:
    """The config's N homographies (N, 3, 3) f64 for an (H, W) image, the identity first; they depend on
    the seed and the image size only (the CPU and torch paths both draw them here)."""
    rng = np.random.default_rng(config.seed)
    ranges = config.homography_ranges()
    return np.stack([np.eye(3)] + [sample_homography(rng, hw, **ranges) for _ in range(config.num_homographies - 1)])


def _polygon_region(polygon: np.ndarray, margin: float) -> np.ndarray:
    """Half-planes (K, 3) of a convex polygon (K, 2) moved inwards by ``margin`` px in Chebyshev distance
    (a negative margin grows it): pixel (x, y) is inside when a x + b y + c >= 0 for all rows."""
    ends = np.roll(polygon, -1, axis=0)
    a, b = polygon[:, 1] - ends[:, 1], ends[:, 0] - polygon[:, 0]
    c = -(a * polygon[:, 0] + b * polygon[:, 1])
    centre = polygon.mean(axis=0)
    sign = np.where(a * centre[0] + b * centre[1] + c < 0, -1.0, 1.0)
    a, b, c = a * sign, b * sign, c * sign
    return np.stack([a, b, c - margin * (np.abs(a) + np.abs(b))], axis=1)


def _project(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """xy (N, 2) f64 mapped by the homography H (3, 3): (N, 2) f64."""
    points = np.c_[xy, np.ones(len(xy))] @ H.T
    return points[:, :2] / points[:, 2:]


@dataclass(frozen=True)
class Adaptation:
    """What homographic adaptation of one (config, image size) needs; image independent.

    homographies (N, 3, 3) f64, the identity first: xy of the image -> xy of warp n.
    seen (N - 1, 8, 3) f64 half-planes: the pixels of warp n that see the image, _EDGE_MARGIN px inside both
    the warped image's outline and the frame (a warp's response is kept there only).
    boxes (N - 1, 4) int64 (y0, y1, x0, x1): bounding box of seen in the warped frame.
    spans (N - 1, 4, 3) f64 half-planes: the pixels of the image whose warp lands within a few pixels of the
    box (where the warped-back response can be non-zero).
    """

    homographies: np.ndarray
    seen: np.ndarray
    boxes: np.ndarray
    spans: np.ndarray


@functools.lru_cache(maxsize=4)
def adaptation(config: KeypointConfig, hw: tuple[int, int]) -> Adaptation:
    """The cached Adaptation of (config, hw)."""
    h, w = hw
    homographies = sample_homographies(config, hw)
    frame = _polygon_region(image_corners(h, w), _EDGE_MARGIN)
    seen, boxes, spans = [], [], []
    for H in homographies[1:]:
        quad = _project(H, image_corners(h, w))
        seen.append(np.concatenate([_polygon_region(quad, _EDGE_MARGIN), frame]))
        lo = np.maximum(np.floor(quad.min(axis=0)), _EDGE_MARGIN).astype(np.int64)
        hi = np.minimum(np.ceil(quad.max(axis=0)) + 1, (w - _EDGE_MARGIN, h - _EDGE_MARGIN)).astype(np.int64)
        hi = np.maximum(hi, lo)
        boxes.append((lo[1], hi[1], lo[0], hi[0]))
        box_corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]], np.float64)
        spans.append(_polygon_region(_project(np.linalg.inv(H), box_corners), -3.0))
    return Adaptation(homographies, np.array(seen).reshape(-1, 8, 3), np.array(boxes, np.int64).reshape(-1, 4),
                      np.array(spans).reshape(-1, 4, 3))


@functools.lru_cache(maxsize=4)
def coverage_weight(config: KeypointConfig, hw: tuple[int, int]) -> np.ndarray:
    """(H, W) f32: 1 / the number of warps (identity included) that see each pixel, bilinearly weighted."""
    warps = adaptation(config, hw)
    count = np.ones(hw, np.float32)
    for H, seen, span in zip(warps.homographies[1:], warps.seen, warps.spans):
        kernels.add_coverage(seen, H, span, count)
    return np.divide(np.float32(1.0), count, out=count)
