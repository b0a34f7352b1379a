import cv2
import numpy as np
import pytest

from labelgen.errors import ConfigError
from labelgen.ops.keypoint_config import KeypointConfig
from labelgen.ops.keypoint_responses import HarrisResponse, ShiTomasiResponse, get_response, register_response
from labelgen.ops.keypoints import detect_keypoints

from .keypoint_images import checkerboard


def test_fast_response_runs_on_the_cpu_path():
    image = np.full((64, 80, 3), 30, np.uint8)
    image[16:40, 20:52] = 220  # a bright rectangle: FAST fires at its four corners
    xy, scores = detect_keypoints(image, KeypointConfig(detector="fast", num_homographies=3))
    corners = np.array([[20, 16], [51, 16], [51, 39], [20, 39]], np.float32)
    dist = np.linalg.norm(corners[:, None] - xy[None], axis=-1)
    assert len(xy) >= 4 and np.all(scores > 0)
    assert dist.min(axis=1).max() <= 2.0, "a keypoint at every corner of the rectangle"


def test_plugged_response_by_name_and_import_path():
    class Dot:
        def response(self, gray):
            out = np.zeros_like(gray)
            out[11, 17] = 1.0
            return out

    register_response("test_dot", Dot)
    xy, _ = detect_keypoints(checkerboard(), KeypointConfig(detector="test_dot", num_homographies=1))
    np.testing.assert_array_equal(xy, [[17, 11]])
    detector = get_response("labelgen.ops.keypoint_responses:HarrisResponse")
    assert isinstance(detector, HarrisResponse)


def test_shi_tomasi_matches_opencv_up_to_scale():
    gray = np.random.default_rng(2).random((30, 40)).astype(np.float32)
    ratio = ShiTomasiResponse().response(gray)[4:-4, 4:-4] / cv2.cornerMinEigenVal(gray, 3, 3)[4:-4, 4:-4]
    np.testing.assert_allclose(ratio, 288.0, rtol=1e-3)


def test_unknown_detectors_raise_typed_errors():
    with pytest.raises(ConfigError, match="not a registered response function"):
        detect_keypoints(checkerboard(), KeypointConfig(detector="superpoint_nope"))
    with pytest.raises(ConfigError, match="cannot be imported"):
        detect_keypoints(checkerboard(), KeypointConfig(detector="no_such_module_xyz:Response"))
    register_response("test_no_response", object)
    with pytest.raises(ConfigError, match="object, which has no response"):
        get_response("test_no_response")
