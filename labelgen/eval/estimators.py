"""Robust estimators of the protocols, chosen with --estimator: OpenCV RANSAC (LoFTR's and glue-factory's calls)
or PoseLib's LO-RANSAC with non-linear refinement (the `eval` extra; LightGlue's tables). Each returns None for
a fit that failed or was degenerate, never raises on the matches it is given."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

ESTIMATORS = ("opencv", "poselib")
# glue-factory's defaults per estimator: OpenCV's threshold is in pixels over the focal length, PoseLib's in pixels
DEFAULT_POSE_PX = {"opencv": 0.5, "poselib": 2.0}
DEFAULT_HOMOGRAPHY_PX = {"opencv": 3.0, "poselib": 3.0}
RANSAC_CONFIDENCE = 0.99999
MIN_POSE_MATCHES = 5
MIN_HOMOGRAPHY_MATCHES = 4
# recoverPose's cheirality test drops points farther than this many baselines; its 4-argument overload uses 50,
# which loses distant buildings seen from a short baseline. LoFTR and glue-factory mean 1e9 but pass it
# positionally, where OpenCV's Python binding takes it for the R output of that 4-argument overload (50 stays):
# only the keyword reaches distanceThresh
CHEIRALITY_DISTANCE = 1e9


@dataclass
class PoseEstimate:
    """Relative pose of camera 1 from camera 0: R (3,3), t (3,) a direction, inliers (M,) bool."""

    R: np.ndarray
    t: np.ndarray
    inliers: np.ndarray


@dataclass
class HomographyEstimate:
    """H (3,3) mapping image 0 pixels to image 1, inliers (M,) bool."""

    H: np.ndarray
    inliers: np.ndarray


def check_estimator(name: str) -> str:
    """`name` if it is an estimator that can run here; ConfigError naming the choices or the missing package."""
    if name not in ESTIMATORS:
        raise ConfigError(f"unknown estimator {name!r}", hint=f"use one of {', '.join(ESTIMATORS)}")
    if name == "poselib":
        try:
            import poselib  # noqa: F401
        except ImportError:
            raise ConfigError("--estimator poselib needs the poselib package",
                              hint='pip install "labelgen[eval]" (poselib 2.0.5)') from None
    return name


def _pinhole(K: np.ndarray) -> dict:
    return {"model": "PINHOLE", "width": 0, "height": 0, "params": [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]}


def opencv_relative_pose(points0: np.ndarray, points1: np.ndarray, K0: np.ndarray, K1: np.ndarray,
                         threshold_px: float, distance: float = CHEIRALITY_DISTANCE) -> PoseEstimate | None:
    """findEssentialMat RANSAC on points (M,2) normalised by K0, K1 (3,3), threshold_px over the mean focal
    length, then recoverPose of each candidate (points up to `distance` baselines away count); the candidate
    with most cheirality inliers wins, none when no candidate has one."""
    import cv2

    if len(points0) < MIN_POSE_MATCHES:
        return None
    focal = np.mean([K0[0, 0], K0[1, 1], K1[0, 0], K1[1, 1]])
    normalised0 = (points0 - K0[:2, 2]) / K0[[0, 1], [0, 1]]
    normalised1 = (points1 - K1[:2, 2]) / K1[[0, 1], [0, 1]]
    try:
        E, mask = cv2.findEssentialMat(normalised0, normalised1, np.eye(3), method=cv2.RANSAC,
                                       prob=RANSAC_CONFIDENCE, threshold=threshold_px / focal)
    except cv2.error:  # the five-point solver's polynomial degenerates (matches on a line, a few values)
        return None
    if E is None or mask is None:
        return None
    best_count, best = 0, None
    for candidate in np.split(E, len(E) // 3):  # up to 10 solutions stacked (3k, 3)
        try:
            count, R, t, _, _ = cv2.recoverPose(candidate, normalised0, normalised1, np.eye(3),
                                                distanceThresh=distance, mask=mask.copy())
        except cv2.error:
            continue
        if count > best_count:
            best_count, best = count, PoseEstimate(R, t.ravel(), mask.ravel() > 0)
    return best


def poselib_relative_pose(points0: np.ndarray, points1: np.ndarray, K0: np.ndarray, K1: np.ndarray,
                          threshold_px: float) -> PoseEstimate | None:
    """PoseLib's estimate_relative_pose (LO-RANSAC + refinement) on pixels (M,2) with pinhole K0, K1, the
    Sampson threshold in pixels."""
    import poselib

    if len(points0) < MIN_POSE_MATCHES:
        return None
    pose, info = poselib.estimate_relative_pose(points0, points1, _pinhole(K0), _pinhole(K1),
                                                {"max_epipolar_error": threshold_px}, {})
    if info["num_inliers"] < MIN_POSE_MATCHES:
        return None
    return PoseEstimate(np.asarray(pose.R), np.asarray(pose.t), np.asarray(info["inliers"], bool))


def opencv_homography(points0: np.ndarray, points1: np.ndarray, threshold_px: float) -> HomographyEstimate | None:
    """cv2.findHomography RANSAC at threshold_px on points (M,2)."""
    import cv2

    if len(points0) < MIN_HOMOGRAPHY_MATCHES:
        return None
    try:
        H, mask = cv2.findHomography(points0, points1, cv2.RANSAC, threshold_px)
    except cv2.error:
        return None
    if H is None or mask is None or not np.isfinite(H).all():
        return None
    return HomographyEstimate(H, mask.ravel() > 0)


def poselib_homography(points0: np.ndarray, points1: np.ndarray, threshold_px: float) -> HomographyEstimate | None:
    """PoseLib's estimate_homography (LO-RANSAC + refinement) at threshold_px on points (M,2)."""
    import poselib

    if len(points0) < MIN_HOMOGRAPHY_MATCHES:
        return None
    H, info = poselib.estimate_homography(points0, points1, {"max_reproj_error": threshold_px}, {})
    if info["num_inliers"] < MIN_HOMOGRAPHY_MATCHES or not np.isfinite(H).all():
        return None
    return HomographyEstimate(np.asarray(H), np.asarray(info["inliers"], bool))


HOMOGRAPHY = {"opencv": opencv_homography, "poselib": poselib_homography}
