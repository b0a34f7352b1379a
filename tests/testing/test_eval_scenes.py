import numpy as np

from labelgen.eval.homography import read_homography
from labelgen.testing.eval_scenes import (
    FOLD_SLOPE,
    fold_homographies,
    look_at,
    make_hpatches,
    random_homography,
    texture,
)


def _project(K, pose, X):
    x = K @ (pose[:3, :3] @ X + pose[:3, 3])
    return x[:2] / x[2]


def test_fold_homographies_map_surface_points_where_the_camera_sees_them():
    K = np.array([[288.0, 0, 159.5], [0, 288, 119.5], [0, 0, 1]])
    K_ref = K.copy()
    K_ref[:2, 2] += (160, 120)
    pose = look_at(np.array([0.8, -0.3, 0.2]), np.array([0.0, 0.0, 4.0]), roll_deg=3)
    depth = 4.0
    homographies = fold_homographies(K_ref, K, pose, depth)
    for X_side, H in ((-1.0, homographies[0]), (1.0, homographies[1])):
        X = np.array([X_side * 0.7, 0.4, depth - FOLD_SLOPE * 0.7])  # on the surface Z = d - slope |X|
        ref = _project(K_ref, np.eye(4), X)
        mapped = H @ np.r_[ref, 1.0]
        np.testing.assert_allclose(mapped[:2] / mapped[2], _project(K, pose, X), atol=1e-9)
    fold_point = np.array([0.0, 0.5, depth])  # both halves agree on the fold line
    ref = np.r_[_project(K_ref, np.eye(4), fold_point), 1.0]
    left, right = homographies[0] @ ref, homographies[1] @ ref
    np.testing.assert_allclose(left[:2] / left[2], right[:2] / right[2], atol=1e-9)


def test_look_at_points_the_optical_axis_at_the_target():
    pose = look_at(np.array([1.0, 0.5, -0.3]), np.array([0.0, 0.0, 4.0]))
    camera_target = pose[:3, :3] @ np.array([0.0, 0.0, 4.0]) + pose[:3, 3]
    np.testing.assert_allclose(camera_target[:2], 0, atol=1e-12)
    np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-12)


def test_hpatches_layout_and_homographies(tmp_path):
    make_hpatches(tmp_path, ("i_a", "v_b"), hw=(60, 80))
    for name in ("i_a", "v_b"):
        assert sorted(p.name for p in (tmp_path / name).iterdir()) == sorted(
            [f"{k}.ppm" for k in range(1, 7)] + [f"H_1_{k}" for k in range(2, 7)])
    np.testing.assert_allclose(read_homography(tmp_path / "i_a" / "H_1_4"), np.eye(3))
    assert not np.allclose(read_homography(tmp_path / "v_b" / "H_1_4"), np.eye(3))
    H = random_homography(np.random.default_rng(0), (60, 80), 0.1)
    corners = np.array([[0, 0, 1], [79, 59, 1]], float) @ H.T
    assert np.all(np.abs(corners[:, :2] / corners[:, 2:] - [[0, 0], [79, 59]]) <= [8, 6])
    assert texture((30, 40), 1).shape == (30, 40, 3)
