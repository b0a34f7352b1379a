import numpy as np

from labelgen.report.colours import CLASS_COLOURS, INVALID_GREY, normal_rgb, semantic_rgb


def test_semantic_rgb_uses_the_fixed_class_colours_and_draws_stray_values_as_ignore():
    semantic = np.array([[0, 1, 2], [3, 255, 7]], np.uint8)
    rgb = semantic_rgb(semantic)
    assert rgb.shape == (2, 3, 3) and rgb.dtype == np.uint8
    for (row, col), class_id in np.ndenumerate(semantic):
        expected = CLASS_COLOURS.get(int(class_id), CLASS_COLOURS[255])
        assert tuple(rgb[row, col]) == expected


def test_normal_rgb_is_moge_colouring_with_grey_invalid():
    normal = np.array([[[0, 0, -1], [1, 0, 0], [0, -1, 0], [0, 0, -1]]], np.float32)
    valid = np.array([[True, True, True, False]])
    rgb = normal_rgb(normal, valid)
    # RGB = (0.5 nx + 0.5, -0.5 ny + 0.5, -0.5 nz + 0.5) * 255
    assert rgb[0, :3].tolist() == [[128, 128, 255], [255, 128, 128], [128, 255, 128]]
    assert tuple(rgb[0, 3]) == INVALID_GREY


def test_keypoint_positions_are_the_score_over_the_highest_on_a_log_scale():
    from labelgen.report.colours import keypoint_positions

    np.testing.assert_allclose(keypoint_positions(np.float32([10.8, 1.08, 0.108, 0.0108, 0.0])), [1, 0.5, 0, 0, 0],
                               atol=1e-6)
    assert keypoint_positions(np.float32([])).shape == (0,)
    np.testing.assert_array_equal(keypoint_positions(np.float32([0.0, np.nan])), [0, 0])


def test_the_normals_key_is_normal_rgb_of_each_direction():
    from labelgen.report.colours import normal_key

    key = dict(normal_key())
    assert key["right"] == (255, 128, 128) and key["up"] == (128, 255, 128)
    assert key["facing the camera"] == (128, 128, 255)
