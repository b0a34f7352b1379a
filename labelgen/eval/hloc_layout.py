"""hloc's features.h5 and matches.h5 (cvg/Hierarchical-Localization: extract_features.py, match_features.py,
utils/parsers.py names_to_pair), written from and read into labelgen's feature layout (feature_layout.py).

features.h5: a group per image name with keypoints (N, 2) float32 xy on the image's stored pixel grid (hloc
rescales every detection onto it: (x + 0.5) s - 0.5), descriptors (D, N), scores (N,), image_size [W, H] of
the stored image; keypoints.attrs["uncertainty"] is the detection's pixel size on that grid. Pixel centres sit at
integer xy, as in labelgen and OpenCV; COLMAP puts them at +0.5 (hloc's triangulation adds 0.5 when it imports
keypoints into a COLMAP database: COLMAP_OFFSET).
matches.h5: a group per pair, named names_to_pair(name0, name1), with matches0 (N0,) int16 (the index into
image 1's keypoints, -1 where unmatched) and matching_scores0 (N0,) float16.
"""
from __future__ import annotations

import numpy as np

from ..ops.camera import grid_points
from .feature_layout import grids

FORMAT = "hloc"            # the file attribute labelgen writes on a features.h5 in hloc's layout
COLMAP_OFFSET = 0.5        # hloc / labelgen keypoint + this = the same point in COLMAP's pixel coordinates
MAX_MATCHED_KEYPOINTS = np.iinfo(np.int16).max  # matches0 is int16 in hloc: indices above this do not fit
DIGEST_ATTR = "image_sha256"  # group attribute: the sha256 of the image file the features describe


def names_to_pair(name0: str, name1: str, separator: str = "/") -> str:
    """hloc's key of a pair in matches.h5 (the "_" separator is its older files' key)."""
    return separator.join((name0.replace("/", "-"), name1.replace("/", "-")))


def to_colmap(keypoints: np.ndarray) -> np.ndarray:
    """Keypoints (N, 2) of a labelgen or hloc file in COLMAP's pixel coordinates (what a COLMAP database holds)."""
    return np.asarray(keypoints, np.float64) + COLMAP_OFFSET


def hloc_group(features: dict) -> tuple[dict[str, np.ndarray], float]:
    """Checked features (feature_layout.py) as hloc's datasets, keypoints carried from the grid they were
    detected on onto the stored image's, and the uncertainty (the detection grid's pixel size there)."""
    native_hw, grid_hw = grids(features)
    keypoints = grid_points(features["keypoints"], grid_hw, native_hw).astype(np.float32)
    uncertainty = float(np.mean([native_hw[0] / grid_hw[0], native_hw[1] / grid_hw[1]]))
    return {"keypoints": keypoints, "descriptors": np.ascontiguousarray(features["descriptors"].T),
            "scores": features["scores"], "image_size": np.asarray(features["native_size"], np.int64)}, uncertainty


def is_hloc_shaped(keypoints_shape: tuple, descriptors_shape: tuple) -> bool | None:
    """True when descriptors are (D, N) to N keypoints (hloc), None when the shapes cannot tell (D == N), False
    otherwise (labelgen's (N, D), or shapes that fit neither: labelgen's checks then say what is wrong)."""
    if len(keypoints_shape) != 2 or len(descriptors_shape) != 2:
        return False
    n = keypoints_shape[0]
    transposed, upright = descriptors_shape[1] == n, descriptors_shape[0] == n
    return None if transposed and upright else transposed


def from_hloc(group: dict) -> dict[str, np.ndarray]:
    """hloc datasets (keypoints, descriptors (D, N), optional scores and image_size) in labelgen's layout
    order: descriptors (N, D); the rest as stored (feature_layout.checked_features checks it)."""
    features = dict(group)
    features["descriptors"] = np.asarray(features["descriptors"]).T
    return features


def matches0(matches: np.ndarray, n0: int) -> tuple[np.ndarray, np.ndarray]:
    """hloc's matches0 (n0,) int16 and matching_scores0 (n0,) float16 of index pairs (K, 2); every pair
    labelgen's matcher keeps scores 1 (it gives no confidence), the unmatched 0. ValueError when an index does
    not fit int16."""
    matches = np.asarray(matches, np.int64).reshape(-1, 2)
    if len(matches) and matches.max() > MAX_MATCHED_KEYPOINTS:
        raise ValueError(f"keypoint index {int(matches.max())} does not fit hloc's int16 matches0 "
                         f"(at most {MAX_MATCHED_KEYPOINTS})")
    out = np.full(n0, -1, np.int16)
    scores = np.zeros(n0, np.float16)
    out[matches[:, 0]] = matches[:, 1]
    scores[matches[:, 0]] = 1.0
    return out, scores


def pairs_of(matches0_array: np.ndarray) -> np.ndarray:
    """Index pairs (K, 2) int64 of a matches0 array (hloc's utils/io.get_matches)."""
    matches0_array = np.asarray(matches0_array)
    i = np.nonzero(matches0_array != -1)[0]
    return np.stack([i, matches0_array[i]], axis=1).astype(np.int64)
