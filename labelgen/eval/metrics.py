"""Error metrics of the LoFTR / LightGlue pose protocol and the D2-Net HPatches protocol."""
from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

AUC_THRESHOLDS = (5, 10, 20)            # the pose protocol's error AUCs, degrees
MMA_THRESHOLDS = tuple(range(1, 11))    # the homography protocol's mean matching accuracies, pixels
SPLITS = {"i": "illumination", "v": "viewpoint"}   # HPatches' splits, by a sequence name's first letter


def error_auc(errors: Iterable[float], thresholds: Sequence[float]) -> dict[float, float]:
    """Area under the cumulative error curve up to each threshold, normalised to [0, 1].

    The standard integration (SuperGlue, LoFTR, LightGlue): errors sorted, recall k/N at the k-th error, the
    curve starting at (0, 0), linear between points and cut at the threshold (flat from the last error below
    it).
    Non-finite errors (failures) count as infinitely large. Empty input gives 0.
    """
    errors = np.asarray(list(errors), np.float64)
    errors = np.where(np.isnan(errors), np.inf, errors)
    if errors.size == 0:
        return {t: 0.0 for t in thresholds}
    errors = np.r_[0.0, np.sort(errors)]
    recall = np.r_[0.0, np.arange(1, errors.size) / (errors.size - 1)]
    aucs = {}
    for threshold in thresholds:
        last = int(np.searchsorted(errors, threshold))
        x = np.r_[errors[:last], threshold]
        y = np.r_[recall[:last], recall[last - 1]]
        aucs[threshold] = float(np.sum(np.diff(x) * (y[1:] + y[:-1])) / 2.0 / threshold)
    return aucs


def match_accuracy(distances: np.ndarray, thresholds: Sequence[float]) -> dict[float, float]:
    """Fraction of matches with reprojection distance <= each threshold, for one image pair.
    distances (M,) px; no match at all scores 0 (as in D2-Net's evaluation)."""
    distances = np.asarray(distances, np.float64)
    if distances.size == 0:
        return {t: 0.0 for t in thresholds}
    return {t: float(np.mean(distances <= t)) for t in thresholds}


def mean_accuracy(per_pair: Sequence[dict], keys: Sequence) -> dict:
    """MMA: per-pair accuracies ({threshold key: fraction}, as match_accuracy gives) averaged over image pairs
    for each key; 0 when there are no pairs."""
    return {key: float(np.mean([pair[key] for pair in per_pair])) if per_pair else 0.0 for key in keys}


def rotation_error_deg(R: np.ndarray, R_gt: np.ndarray) -> float:
    """Angle of R^T R_gt in degrees, both (3, 3)."""
    cos = np.clip((np.trace(R.T @ R_gt) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos)))


def translation_error_deg(t: np.ndarray, t_gt: np.ndarray) -> float:
    """Angle between translation directions in degrees, folded to [0, 90] (an essential matrix fixes t only
    up to sign). t, t_gt (3,); a zero vector gives 90."""
    norm = np.linalg.norm(t) * np.linalg.norm(t_gt)
    if norm == 0:
        return 90.0
    angle = float(np.degrees(np.arccos(np.clip(np.dot(t, t_gt) / norm, -1.0, 1.0))))
    return min(angle, 180.0 - angle)


def relative_pose(pose0: np.ndarray, pose1: np.ndarray) -> np.ndarray:
    """T_0to1 = T1 T0^-1 (4, 4) from two world-to-camera poses (4, 4)."""
    return np.asarray(pose1, np.float64) @ np.linalg.inv(np.asarray(pose0, np.float64))


def pose_error_deg(T_0to1: np.ndarray, R: np.ndarray, t: np.ndarray) -> tuple[float, float, float]:
    """(max(R error, t error), R error, t error) in degrees of an estimate (R (3,3), t (3,)) against the
    ground-truth T_0to1 (4, 4)."""
    error_R = rotation_error_deg(R, T_0to1[:3, :3])
    error_t = translation_error_deg(np.ravel(t), T_0to1[:3, 3])
    return max(error_R, error_t), error_R, error_t


def apply_homography(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (N,2) xy mapped through H (3, 3) -> (N,2)."""
    points = np.asarray(points, np.float64).reshape(-1, 2)
    mapped = np.c_[points, np.ones(len(points))] @ np.asarray(H, np.float64).T
    return mapped[:, :2] / mapped[:, 2:]


def corner_error(H_est: np.ndarray, H_gt: np.ndarray, size_wh: tuple[int, int]) -> float:
    """Mean distance in px between the four image corners (0,0), (W,0), (0,H), (W,H) of the first image mapped
    by the estimated and by the true homography (glue-factory's homography_corner_error, whose AUC LightGlue
    reports; docs/formats.md says why not SuperPoint's (W-1, H-1))."""
    w, h = size_wh
    corners = np.array([[0, 0], [w, 0], [0, h], [w, h]], np.float64)
    difference = apply_homography(H_est, corners) - apply_homography(H_gt, corners)
    return float(np.mean(np.linalg.norm(difference, axis=1)))
