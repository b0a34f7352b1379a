import cv2
import numpy as np
import pytest
import torch

from labelgen.demo.dataset import make_demo_dataset
from labelgen.errors import ConfigError
from labelgen.ops.keypoint_config import KeypointConfig
from labelgen.ops.keypoint_responses import get_response
from labelgen.ops.keypoints import detect_keypoints, nms_top_k
from labelgen.ops.keypoints_torch import (
    aggregate_response_torch,
    detect_keypoints_batch,
    detect_keypoints_torch,
    has_torch_response,
    nms_top_k_torch,
)

from .keypoint_images import checkerboard


@pytest.fixture(scope="module")
def demo_images(tmp_path_factory):
    root = tmp_path_factory.mktemp("demo")
    dataset = make_demo_dataset(root, n_scenes=2, n_images=2)
    return [cv2.imread(str(root / item.image))[:, :, ::-1].copy() for item in dataset.images]


def match_rates(a, b, tolerance=1.0):
    """Fraction of a's points with a b point within tolerance px, and of b's points with an a point."""
    dist = np.linalg.norm(a[:, None] - b[None], axis=-1)
    return (dist.min(axis=1) <= tolerance).mean(), (dist.min(axis=0) <= tolerance).mean()


def as_gray_tensor(images, dtype=torch.float32):
    grays = np.stack([cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) for image in images])
    return torch.from_numpy(grays)[:, None].to(dtype) / 255.0


@pytest.mark.parametrize("detector", ["shi_tomasi", "harris"])
def test_torch_path_finds_the_cpu_keypoints_on_a_checkerboard(detector):
    config = KeypointConfig(detector=detector)
    cpu_xy, _ = detect_keypoints(checkerboard(), config)
    (torch_xy, scores), = detect_keypoints_batch([checkerboard()], config, "cpu")
    assert len(torch_xy) == len(cpu_xy) == 63
    assert min(match_rates(cpu_xy, torch_xy, tolerance=0.0)) == 1.0
    assert torch_xy.dtype == np.float32 and scores.dtype == np.float32 and np.all(np.diff(scores) <= 0)


@pytest.mark.parametrize("top", [100, 1024])
def test_torch_path_matches_the_cpu_path_on_real_texture(demo_images, top):
    config = KeypointConfig(top_k=top)
    found = detect_keypoints_batch(demo_images, config, "cpu")
    for image, (torch_xy, torch_scores) in zip(demo_images, found):
        cpu_xy, cpu_scores = detect_keypoints(image, config)
        assert len(cpu_xy) > 50
        cpu_to_torch, torch_to_cpu = match_rates(cpu_xy, torch_xy)
        assert cpu_to_torch >= 0.95 and torch_to_cpu >= 0.95, (cpu_to_torch, torch_to_cpu)
        np.testing.assert_allclose(torch_scores[:10], cpu_scores[:10], rtol=0.05)


def test_batched_equals_one_image_at_a_time(demo_images):
    config = KeypointConfig(num_homographies=6, top_k=300)
    together = detect_keypoints_batch(demo_images, config, "cpu")
    for image, (xy, scores) in zip(demo_images, together):
        (alone_xy, alone_scores), = detect_keypoints_batch([image], config, "cpu")
        np.testing.assert_array_equal(xy, alone_xy)
        np.testing.assert_allclose(scores, alone_scores, rtol=1e-6)


def test_torch_path_keeps_the_input_dtype_and_device(demo_images):
    gray = as_gray_tensor(demo_images[:1], torch.float64)
    response = aggregate_response_torch(gray, get_response("shi_tomasi"), KeypointConfig(num_homographies=3))
    assert response.dtype == torch.float64 and response.device == gray.device and response.shape == (1, 120, 160)
    single = aggregate_response_torch(gray.float(), get_response("shi_tomasi"), KeypointConfig(num_homographies=3))
    np.testing.assert_allclose(single.numpy(), response.numpy(), rtol=1e-3, atol=1e-6 * float(response.max()))


def test_one_homography_is_plain_detection(demo_images):
    config = KeypointConfig(num_homographies=1)
    (xy, _), = detect_keypoints_torch(as_gray_tensor(demo_images[:1]), config)
    assert min(match_rates(detect_keypoints(demo_images[0], config)[0], xy.numpy())) >= 0.99


def test_torch_nms_spacing_top_k_threshold_border_and_plateaus():
    rng = np.random.default_rng(0)
    response = torch.from_numpy(rng.random((2, 40, 50)).astype(np.float32))
    response[0, 10:13, 20:23] = 2.0  # a plateau: equal maxima must still give one point
    response[1] = 0.0  # flat: nothing
    (xy, scores), (flat_xy, flat_scores) = nms_top_k_torch(response, radius=4, top_k=30, threshold=0.0, border=3)
    assert 0 < len(xy) <= 30 and len(flat_xy) == 0 and len(flat_scores) == 0
    cheb = (xy[:, None] - xy[None]).abs().amax(-1) + torch.eye(len(xy)) * 1e9
    assert cheb.min() > 4
    assert xy.min() >= 3 and xy[:, 0].max() <= 50 - 1 - 3 and xy[:, 1].max() <= 40 - 1 - 3
    assert scores[0] == 2.0 and int((scores == 2.0).sum()) == 1 and xy[0].tolist() == [20.0, 10.0]
    cpu_xy, cpu_scores = nms_top_k(response[0].numpy(), radius=4, top_k=30, threshold=0.0, border=3)
    np.testing.assert_array_equal(xy.numpy(), cpu_xy)
    np.testing.assert_array_equal(scores.numpy(), cpu_scores)


def test_opencv_only_responses_have_no_torch_path():
    assert has_torch_response(get_response("shi_tomasi")) and has_torch_response(get_response("harris"))
    assert not has_torch_response(get_response("fast"))
    with pytest.raises(ConfigError, match="no torch response"):
        detect_keypoints_torch(torch.zeros(1, 1, 16, 16), KeypointConfig(detector="fast"))


def test_torch_response_matches_the_numpy_one():
    gray = np.random.default_rng(3).random((30, 40)).astype(np.float32)
    for name in ("shi_tomasi", "harris"):
        detector = get_response(name)
        ours = detector.response_torch(torch.from_numpy(gray)[None, None])[0, 0].numpy()
        reference = detector.response(gray)
        np.testing.assert_allclose(ours, reference, rtol=1e-4, atol=1e-5 * reference.max())
