import cv2
import numpy as np
import pytest

from labelgen.demo.dataset import make_demo_dataset
from labelgen.errors import ShapeError
from labelgen.ops import keypoint_warps
from labelgen.ops.keypoint_config import KeypointConfig
from labelgen.ops.keypoint_responses import ShiTomasiResponse, get_response, register_response
from labelgen.ops.keypoints import aggregate_response, detect_keypoints, nms_top_k

from .keypoint_images import SQUARE, checkerboard


def inner_corners(h=64, w=80, square=SQUARE):
    # a square boundary at column k*square lies between pixel centres k*square-1 and k*square
    xs = np.arange(square, w, square) - 0.5
    ys = np.arange(square, h, square) - 0.5
    return np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)


@pytest.mark.parametrize("detector", ["shi_tomasi", "harris"])
def test_finds_every_inner_checkerboard_corner(detector):
    xy, scores = detect_keypoints(checkerboard(), KeypointConfig(detector=detector))
    truth = inner_corners()
    dist = np.linalg.norm(truth[:, None] - xy[None], axis=-1)
    # a corner lies between four pixel centres, 0.71 px from each: the keypoint is one of them
    assert dist.min(axis=1).max() <= 0.71, "every inner corner has a keypoint at a pixel next to it"
    assert dist.min(axis=0).max() <= 0.71, "every keypoint is an inner corner"
    assert len(xy) == len(truth)
    assert xy.dtype == np.float32 and scores.dtype == np.float32 and np.all(np.diff(scores) <= 0)


def test_deterministic_for_a_seed_and_seed_matters():
    rng = np.random.default_rng(1)
    image = (rng.random((48, 64, 3)) * 255).astype(np.uint8)
    a = detect_keypoints(image, KeypointConfig(num_homographies=6, seed=3))
    b = detect_keypoints(image.copy(), KeypointConfig(num_homographies=6, seed=3))
    c = detect_keypoints(image, KeypointConfig(num_homographies=6, seed=4))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not (len(a[1]) == len(c[1]) and np.array_equal(a[1], c[1]))


@pytest.fixture(scope="module")
def demo_images(tmp_path_factory):
    """RGB views of the demo scene (textured boxes), 120x160."""
    root = tmp_path_factory.mktemp("demo")
    dataset = make_demo_dataset(root, n_scenes=1, n_images=3)
    return [cv2.imread(str(root / item.image))[:, :, ::-1].copy() for item in dataset.images]


def test_bit_identical_across_opencv_thread_counts(demo_images):
    image = cv2.resize(demo_images[0], (480, 360))  # large enough for OpenCV to split work across threads
    config = KeypointConfig(num_homographies=4)
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    before = cv2.getNumThreads()
    try:
        results = []
        for threads in (1, 4):
            cv2.setNumThreads(threads)
            keypoint_warps.coverage_weight.cache_clear()
            dense = aggregate_response(gray, get_response("shi_tomasi"), config)
            results.append((dense, *detect_keypoints(image, config)))
    finally:
        cv2.setNumThreads(before)
    for one, four in zip(*results):  # the dense map too: OpenCV's float warps differ in a few dozen pixels
        np.testing.assert_array_equal(one, four)


def test_response_without_fused_kernel_gives_the_same_keypoints(demo_images):
    class PlainShiTomasi:  # a user response function: numpy only, so the generic warp path runs
        def response(self, gray):
            return ShiTomasiResponse().response(gray)

    register_response("test_plain_shi_tomasi", PlainShiTomasi)
    for image in demo_images:
        fused = detect_keypoints(image, KeypointConfig(num_homographies=5))
        plain = detect_keypoints(image, KeypointConfig(num_homographies=5, detector="test_plain_shi_tomasi"))
        np.testing.assert_array_equal(plain[0], fused[0])
        np.testing.assert_allclose(plain[1], fused[1], rtol=1e-5)


def test_images_too_small_for_a_keypoint_give_none():
    for shape in [(1, 1, 3), (1, 7, 3), (2, 2, 3), (5, 5, 3)]:
        xy, scores = detect_keypoints(np.full(shape, 128, np.uint8))
        assert xy.shape == (0, 2) and scores.shape == (0,)


def test_nms_spacing_top_k_threshold_and_border():
    rng = np.random.default_rng(0)
    response = rng.random((40, 50)).astype(np.float32)
    response[10:13, 20:23] = 2.0  # a plateau: equal maxima must still give one point
    xy, scores = nms_top_k(response, radius=4, top_k=30, threshold=0.0, border=3)
    assert 0 < len(xy) <= 30
    cheb = np.abs(xy[:, None] - xy[None]).max(-1) + np.eye(len(xy)) * 1e9
    assert cheb.min() > 4
    assert xy.min() >= 3 and xy[:, 0].max() <= 50 - 1 - 3 and xy[:, 1].max() <= 40 - 1 - 3
    assert scores[0] == 2.0 and np.sum(scores == 2.0) == 1
    high, _ = nms_top_k(response, radius=4, top_k=0, threshold=0.9, border=3)
    assert len(high) == 1
    flat, _ = nms_top_k(np.zeros((20, 20), np.float32), radius=4, top_k=10, threshold=0.0, border=0)
    assert flat.shape == (0, 2)


def test_bad_images_raise_typed_errors():
    with pytest.raises(ShapeError):
        detect_keypoints(np.zeros((10, 10), np.uint8))
    with pytest.raises(ShapeError):
        detect_keypoints(np.zeros((10, 10, 3), np.float32))
