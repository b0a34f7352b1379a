"""Fixed colourings of label maps, as RGB uint8 images (H, W, 3) ready for imshow."""
from __future__ import annotations

import cv2
import numpy as np

from ..spec import CLASS_KEYS, IGNORE_CLASS

# class id -> RGB; fixed so every preview and report reads the same way
CLASS_COLOURS = {
    0: (66, 133, 244),    # volatile: blue (sky, water)
    1: (230, 160, 40),    # stable: amber (buildings, ground)
    2: (220, 50, 50),     # dynamic: red (people, vehicles)
    3: (60, 170, 70),     # short_term: green (vegetation)
    IGNORE_CLASS: (0, 0, 0),
}
CLASS_LABELS = CLASS_KEYS
INVALID_GREY = (128, 128, 128)


def _lut() -> np.ndarray:
    lut = np.zeros((256, 3), np.uint8)
    lut[:] = CLASS_COLOURS[IGNORE_CLASS]
    for class_id, rgb in CLASS_COLOURS.items():
        lut[class_id] = rgb
    return lut


_CLASS_LUT = _lut()


def semantic_rgb(semantic: np.ndarray) -> np.ndarray:
    """Class map uint8 (H, W) in {0,1,2,3,255} -> RGB (H, W, 3); values outside the classes draw as ignore."""
    return _CLASS_LUT[np.asarray(semantic, np.uint8)]


def normal_rgb(normal: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Unit normals (H, W, 3), OpenCV camera frame -> MoGe colouring
    RGB = (0.5 nx + 0.5, -0.5 ny + 0.5, -0.5 nz + 0.5) * 255; invalid pixels grey."""
    n = np.asarray(normal, np.float32)
    rgb = np.stack([0.5 * n[..., 0] + 0.5, -0.5 * n[..., 1] + 0.5, -0.5 * n[..., 2] + 0.5], axis=-1)
    rgb = np.rint(np.clip(rgb, 0.0, 1.0) * 255.0).astype(np.uint8)
    rgb[~np.asarray(valid, bool)] = INVALID_GREY
    return rgb


# directions a normal can face (OpenCV camera frame: x right, y down, z forward) and their names, for keys
NORMAL_KEY = (("right", (1.0, 0.0, 0.0)), ("left", (-1.0, 0.0, 0.0)), ("up", (0.0, -1.0, 0.0)),
              ("down", (0.0, 1.0, 0.0)), ("facing the camera", (0.0, 0.0, -1.0)))


def normal_key() -> list[tuple[str, tuple[int, int, int]]]:
    """(direction, RGB) of the NORMAL_KEY directions in normal_rgb's colouring: the normals column's key."""
    rgb = normal_rgb(np.array([n for _, n in NORMAL_KEY], np.float32)[None], np.ones((1, len(NORMAL_KEY)), bool))
    return [(name, tuple(int(c) for c in colour)) for (name, _), colour in zip(NORMAL_KEY, rgb[0])]


# OpenCV's copies of matplotlib's perceptual colour maps (the preview's matplotlib figure uses the originals)
HEAT_MAPS = {"viridis": cv2.COLORMAP_VIRIDIS, "magma": cv2.COLORMAP_MAGMA, "cool": cv2.COLORMAP_COOL}


def heat_lut(name: str) -> np.ndarray:
    """(256, 3) RGB uint8 of colour map `name` (a HEAT_MAPS key) over 0..1."""
    return cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], HEAT_MAPS[name])[:, 0, ::-1]


KEYPOINT_MAP = "cool"
KEYPOINT_SCALE = "score / the sample's highest (log)"
KEYPOINT_FLOOR = 0.01   # the scale's low end, as a fraction of the highest score (keypoints.threshold's default)
KEYPOINT_TICKS = ((0.0, "1/100"), (0.5, "1/10"), (1.0, "1"))   # (position on the colour map, its label)


def keypoint_positions(scores: np.ndarray) -> np.ndarray:
    """Keypoint scores (N,) -> their positions (N,) float32 in [0, 1] on the colour map: the one keypoint
    colour scale of the preview and the report. Stored scores are the detector's response in any range,
    mostly a few hundredths to a few tenths of the sample's highest, so the scale is that ratio on a log
    axis from KEYPOINT_FLOOR (0) to 1 (1)."""
    scores = np.nan_to_num(np.asarray(scores, np.float32))
    top = float(scores.max()) if scores.size else 0.0
    if top <= 0:
        return np.zeros_like(scores)
    ratio = np.clip(scores / top, KEYPOINT_FLOOR, 1.0)
    return (np.log10(ratio) / -np.log10(KEYPOINT_FLOOR) + 1.0).astype(np.float32)


def heat_rgb(values: np.ndarray, valid: np.ndarray, name: str) -> np.ndarray:
    """Values (H, W) in [0, 1] -> RGB (H, W, 3) through colour map `name`; invalid pixels grey."""
    index = np.rint(np.clip(np.nan_to_num(np.asarray(values, np.float32)), 0.0, 1.0) * 255.0).astype(np.uint8)
    rgb = heat_lut(name)[index]
    rgb[~np.asarray(valid, bool)] = INVALID_GREY
    return rgb
