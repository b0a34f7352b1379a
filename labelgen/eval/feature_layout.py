"""The per-image feature layout every extractor gives and every reader checks (a cache entry, a group of a
features:FILE.h5): keypoints (N,2) finite f32 xy, scores (N,) finite f32, descriptors (N,D) f32 or uint8 packed
bits, image_size and native_size [W,H] positive integers."""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..ops.camera import Camera

FEATURE_KEYS = ("keypoints", "scores", "descriptors", "image_size", "native_size")
FORMAT = "labelgen-features-1"   # the file attribute of a features.h5 in labelgen's layout (hloc_layout: hloc's)


def _size(value, name: str) -> np.ndarray:
    size = np.asarray(value)
    if size.shape != (2,) or size.dtype.kind not in "iuf" or not np.all(np.isfinite(size)):
        raise ValueError(f"{name} must be [W, H], got shape {size.shape} {size.dtype}")
    if np.any(size < 1) or np.any(size != np.round(size)):
        raise ValueError(f"{name} must be two positive integers, got {size.tolist()}")
    return size.astype(np.int64)


def _layout(features: dict) -> dict[str, np.ndarray]:
    keypoints, scores, descriptors = (np.asarray(features[key]) for key in FEATURE_KEYS[:3])
    if keypoints.dtype.kind not in "iuf" or keypoints.ndim != 2 or keypoints.shape[1] != 2:
        raise ValueError(f"keypoints must be (N, 2) numbers, got shape {keypoints.shape} {keypoints.dtype}")
    if not np.isfinite(keypoints).all():
        raise ValueError("keypoints hold NaN or infinite values")
    n = len(keypoints)
    if scores.dtype.kind not in "iuf" or scores.shape != (n,) or not np.isfinite(scores).all():
        raise ValueError(f"scores must be ({n},) finite numbers, got shape {scores.shape} {scores.dtype}")
    if descriptors.dtype != np.uint8 and descriptors.dtype.kind not in "iuf":
        raise ValueError(f"descriptors must be float or uint8 (packed bits), got {descriptors.dtype}")
    if descriptors.ndim != 2 or len(descriptors) != n or descriptors.shape[1] < 1:
        raise ValueError(f"descriptors must be ({n}, D) to pair with the keypoints, got {descriptors.shape}")
    if descriptors.dtype != np.uint8:
        descriptors = descriptors.astype(np.float32)
        if not np.isfinite(descriptors).all():
            raise ValueError("descriptors hold NaN or infinite values")
    return {"keypoints": keypoints.astype(np.float32), "scores": scores.astype(np.float32),
            "descriptors": descriptors, "image_size": _size(features["image_size"], "image_size"),
            "native_size": _size(features["native_size"], "native_size")}


def grids(features: dict) -> tuple[tuple[int, int], tuple[int, int]]:
    """((H0, W0), (H, W)): the stored image's grid and the grid the features were detected on."""
    (w0, h0), (w, h) = features["native_size"], features["image_size"]
    return (int(h0), int(w0)), (int(h), int(w))


def detection_camera(K: np.ndarray, features: dict) -> Camera:
    """The stored image's camera K (3, 3) carried onto the grid the features were detected on."""
    native_hw, grid_hw = grids(features)
    return Camera(K, native_hw).resized(grid_hw)


def checked_features(features: dict, *, path, what: str) -> dict[str, np.ndarray]:
    """`features` in the common layout (dtypes normalised), or InputError kind bad_features naming `path` and
    `what` (the group or image) and what is wrong."""
    try:
        return _layout(features)
    except ValueError as err:
        raise InputError(f"{what}: {err}", path=path, kind="bad_features",
                         hint="write features in export-features' layout") from None


def descriptor_kind(features: dict) -> tuple[str, int]:
    """("binary" | "float", D) of checked features: images of one method must agree to be matched."""
    descriptors = features["descriptors"]
    return ("binary" if descriptors.dtype == np.uint8 else "float", int(descriptors.shape[1]))
