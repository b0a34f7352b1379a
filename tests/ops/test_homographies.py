import numpy as np

from labelgen.ops.homographies import image_corners, sample_homography
from labelgen.ops.keypoint_config import KeypointConfig
from labelgen.ops.keypoint_warps import sample_homographies


def test_zero_ranges_give_the_identity():
    H = sample_homography(np.random.default_rng(0), (30, 40), max_rotation_deg=0.0, scale_range=(1.0, 1.0),
                          max_perspective=0.0, max_translation=0.0)
    np.testing.assert_allclose(H, np.eye(3), atol=1e-9)


def test_a_pure_rotation_turns_the_corners_about_the_centre():
    h, w = 31, 41
    H = sample_homography(np.random.default_rng(5), (h, w), max_rotation_deg=30.0, scale_range=(1.0, 1.0),
                          max_perspective=0.0, max_translation=0.0)
    corners = np.c_[image_corners(h, w), np.ones(4)] @ H.T
    moved = corners[:, :2] / corners[:, 2:]
    centre = np.array([(w - 1) / 2, (h - 1) / 2])
    np.testing.assert_allclose(np.linalg.norm(moved - centre, axis=1),
                               np.linalg.norm(image_corners(h, w) - centre, axis=1), rtol=1e-5)
    assert not np.allclose(moved, image_corners(h, w), atol=0.5)


def test_a_configs_homographies_start_with_the_identity_and_depend_on_seed_and_size():
    config = KeypointConfig(num_homographies=5, seed=2)
    warps = sample_homographies(config, (48, 64))
    assert warps.shape == (5, 3, 3) and warps.dtype == np.float64
    np.testing.assert_array_equal(warps[0], np.eye(3))
    np.testing.assert_array_equal(warps, sample_homographies(config, (48, 64)))
    assert not np.allclose(warps[1:], sample_homographies(KeypointConfig(num_homographies=5, seed=3), (48, 64))[1:])
    assert not np.allclose(warps[1:], sample_homographies(config, (60, 64))[1:])
