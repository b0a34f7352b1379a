import cv2
import numpy as np
import pytest

from labelgen.errors import ConfigError
from labelgen.eval.estimators import (
    check_estimator,
    opencv_homography,
    opencv_relative_pose,
    poselib_homography,
    poselib_relative_pose,
)
from labelgen.eval.metrics import apply_homography, corner_error, pose_error_deg
from labelgen.testing.eval_scenes import look_at, random_homography

from ..optional import POSELIB

K = np.array([[288.0, 0, 159.5], [0, 288, 119.5], [0, 0, 1]])


def _project(pose, X):
    x = (K @ (pose[:3, :3] @ X.T + pose[:3, 3:])).T
    return x[:, :2] / x[:, 2:]


def _pair(depths, baseline=1.0, n=300, noise=0.3, seed=0):
    """Pixels (n,2) of points at `depths` (baselines away) in two cameras one `baseline` apart, with noise."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(*depths, n)
    X = np.c_[rng.uniform(-0.4, 0.4, (n, 2)) * z[:, None], z]
    pose = look_at(np.array([baseline, 0.1, 0.0]), np.array([0.0, 0.0, np.mean(depths)]), roll_deg=2)
    shifts = rng.normal(0, noise, (2, n, 2))
    return _project(np.eye(4), X) + shifts[0], _project(pose, X) + shifts[1], pose


def test_distant_points_still_count_for_cheirality():
    """Points 60 to 400 baselines away: LoFTR's call, recoverPose(E, p0, p1, I, 1e9, mask=m), binds 1e9 to the
    R output of the 4-argument overload, whose distance threshold 50 counts none of them; the keyword
    distanceThresh counts them all and picks the right decomposition."""
    p0, p1, pose = _pair((60.0, 400.0), noise=0.0)
    n0, n1 = (p0 - K[:2, 2]) / K[0, 0], (p1 - K[:2, 2]) / K[0, 0]
    E, mask = cv2.findEssentialMat(n0, n1, np.eye(3), method=cv2.RANSAC, prob=0.99999, threshold=0.5 / K[0, 0])
    loftr = cv2.recoverPose(E[:3], n0, n1, np.eye(3), 1e9, mask=mask.copy())
    assert len(loftr) == 4 and loftr[0] == 0  # no cheirality evidence: its R is whichever came first
    estimate = opencv_relative_pose(p0, p1, K, K, 0.5)
    assert estimate is not None and estimate.inliers.sum() == 300
    assert pose_error_deg(pose, estimate.R, estimate.t)[0] < 0.1
    assert opencv_relative_pose(p0, p1, K, K, 0.5, distance=50) is None  # no candidate has an inlier


@POSELIB
def test_matches_on_an_image_edge_are_no_estimate_not_an_error():
    """240 matches mostly on x = 0 with three x values in the other image make the five-point solver's
    polynomial degenerate (cv2.error in solvePoly); the pair has no pose, the evaluation goes on."""
    rng = np.random.default_rng(0)
    p0 = np.c_[np.zeros(240), rng.integers(0, 240, 240)].astype(float)
    p0[:20] = rng.uniform(0, 320, (20, 2))
    p1 = p0.copy()
    p1[:, 0] = rng.choice([0.0, 1.0, 2.0], 240)
    p1[:, 1] += rng.integers(-2, 3, 240)
    n0, n1 = (p0 - K[:2, 2]) / K[0, 0], (p1 - K[:2, 2]) / K[0, 0]
    with pytest.raises(cv2.error, match="solvePoly"):  # the call as LoFTR makes it
        cv2.findEssentialMat(n0, n1, np.eye(3), method=cv2.RANSAC, prob=0.99999, threshold=0.5 / K[0, 0])
    assert opencv_relative_pose(p0, p1, K, K, 0.5) is None
    assert opencv_homography(np.zeros((10, 2)), np.zeros((10, 2)), 3.0) is None
    assert poselib_homography(np.zeros((3, 2)), np.zeros((3, 2)), 3.0) is None
    assert poselib_relative_pose(p0[:4], p1[:4], K, K, 2.0) is None


@POSELIB
def test_opencv_and_poselib_agree_on_a_clean_pair():
    p0, p1, pose = _pair((3.0, 8.0), noise=0.1)
    estimates = [opencv_relative_pose(p0, p1, K, K, 0.5), poselib_relative_pose(p0, p1, K, K, 2.0)]
    for estimate in estimates:
        assert pose_error_deg(pose, estimate.R, estimate.t)[0] < 1.0 and estimate.inliers.mean() > 0.9
    assert pose_error_deg(np.r_[np.c_[estimates[0].R, estimates[0].t], [[0, 0, 0, 1]]], estimates[1].R,
                          estimates[1].t)[0] < 1.0
    H = random_homography(np.random.default_rng(1), (240, 320), 0.1)
    points = np.random.default_rng(2).uniform(0, 320, (200, 2))
    moved = apply_homography(H, points)
    for estimator in (opencv_homography, poselib_homography):
        estimate = estimator(points, moved, 3.0)
        assert corner_error(estimate.H, H, (320, 240)) < 1e-3 and estimate.inliers.all()


@POSELIB
def test_estimator_names_are_checked():
    assert check_estimator("poselib") == "poselib"
    with pytest.raises(ConfigError, match="unknown estimator 'colmap'"):
        check_estimator("colmap")
