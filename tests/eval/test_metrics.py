import numpy as np
import pytest

from labelgen.eval.metrics import (
    apply_homography,
    corner_error,
    error_auc,
    match_accuracy,
    mean_accuracy,
    pose_error_deg,
    relative_pose,
    rotation_error_deg,
    translation_error_deg,
)


def _rotation_z(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def test_auc_of_hand_worked_errors():
    # errors 1, 2, 4, inf: recall curve (0,0) (1,1/4) (2,2/4) (4,3/4), cut at the threshold flat at the recall
    # of the last error below it (SuperGlue / LoFTR / LightGlue)
    errors = [4.0, np.inf, 1.0, 2.0]
    aucs = error_auc(errors, [1, 1.5, 3, 5])
    assert aucs[1] == 0.0  # the error equal to the threshold is not below it
    assert aucs[1.5] == pytest.approx((0.125 + 0.125) / 1.5)  # triangle to (1, 1/4), flat to 1.5
    # (0..1) 0.125 + (1..2) 0.375 + (2..3) flat 0.5 = 1.0, over 3
    assert aucs[3] == pytest.approx(1.0 / 3)
    # 0.125 + 0.375 + (2..4) 1.25 + (4..5) 0.75 = 2.5, over 5
    assert aucs[5] == pytest.approx(2.5 / 5)


def test_auc_edge_cases():
    assert error_auc([0.0, 0.0], [5])[5] == pytest.approx(1.0)
    assert error_auc([np.inf, np.nan], [5])[5] == 0.0
    assert error_auc([], [5, 10]) == {5: 0.0, 10: 0.0}
    # ramp to (2.5, 1), then flat at 1
    assert error_auc([2.5], [5])[5] == pytest.approx((0.5 * 2.5 * 1.0 + 2.5 * 1.0) / 5)


def test_match_accuracy_and_its_mean_over_pairs():
    accuracy = match_accuracy(np.array([0.5, 1.0, 2.5, 7.0]), [1, 3, 10])
    assert accuracy == {1: 0.5, 3: 0.75, 10: 1.0}
    assert match_accuracy(np.array([]), [1, 3]) == {1: 0.0, 3: 0.0}
    mma = mean_accuracy([accuracy, {1: 0.0, 3: 0.25, 10: 0.5}], [1, 3, 10])
    assert mma == {1: 0.25, 3: 0.5, 10: 0.75}
    assert mean_accuracy([], ["1"]) == {"1": 0.0}


def test_pose_errors_hand_examples():
    assert rotation_error_deg(_rotation_z(0), _rotation_z(30)) == pytest.approx(30)
    assert translation_error_deg(np.array([1.0, 0, 0]), np.array([1.0, 1.0, 0])) == pytest.approx(45)
    assert translation_error_deg(np.array([-1.0, 0, 0]), np.array([1.0, 0, 0])) == pytest.approx(0)  # no sign
    assert translation_error_deg(np.zeros(3), np.array([1.0, 0, 0])) == 90.0
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = _rotation_z(10), [0, 0, 2.0]
    error, error_R, error_t = pose_error_deg(T, _rotation_z(13), np.array([0, 1.0, 1.0]))
    assert (error_R, error_t) == (pytest.approx(3), pytest.approx(45)) and error == error_t


def test_relative_pose_composes_world_to_camera_poses():
    pose0, pose1 = np.eye(4), np.eye(4)
    pose0[:3, 3] = [1, 0, 0]
    pose1[:3, :3], pose1[:3, 3] = _rotation_z(90), [0, 2, 0]
    X = np.array([0.3, -0.2, 5.0, 1.0])
    np.testing.assert_allclose(relative_pose(pose0, pose1) @ (pose0 @ X), pose1 @ X)


def test_homography_and_corner_error():
    H = np.array([[2.0, 0, 1], [0, 2, 0], [0, 0, 1]])
    np.testing.assert_allclose(apply_homography(H, [[1, 1], [0, 3]]), [[3, 2], [1, 6]])
    shifted = np.array([[1.0, 0, 3], [0, 1, 4], [0, 0, 1]])
    assert corner_error(shifted, np.eye(3), (10, 8)) == pytest.approx(5.0)
    assert corner_error(H, H, (10, 8)) == 0.0
