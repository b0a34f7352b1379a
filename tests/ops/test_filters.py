"""The OpenCV (numpy) and torch kernels must agree to 1e-5 (the docs/labels.md tolerances are far looser)."""
import numpy as np
import pytest
import torch

from labelgen.ops import filters
from labelgen.ops.cpu_kernels import valid_percentiles
from labelgen.ops.normals import normals_from_depth
from labelgen.ops.quantiles import masked_percentiles
from labelgen.ops.stability import depth_stability
from labelgen.spec import LabelSpec


def rough_depth(seed=1):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(1, 3, (2, 30, 40)).astype(np.float32)
    depth[:, :5] = 0
    depth[0, 10, 10] = np.nan
    depth[1, 20, 30] = -np.inf
    return depth


@pytest.mark.parametrize("spec", [LabelSpec(), LabelSpec(normalize="log"), LabelSpec(normalize="none"),
                                  LabelSpec(holes="unstable")])
def test_stability_numpy_and_torch_kernels_agree(spec, device):
    depth = rough_depth()
    s1, v1 = depth_stability(depth, spec)
    s2, v2 = depth_stability(torch.from_numpy(depth).to(device), spec)
    np.testing.assert_array_equal(v1, v2.cpu().numpy())
    np.testing.assert_allclose(s1, s2.cpu().numpy(), atol=1e-5, rtol=0)


def test_normals_numpy_and_torch_kernels_agree(device):
    depth = rough_depth(2)
    K = np.stack([np.array([[40.0, 0, 20], [0, 41.0, 14], [0, 0, 1]])] * 2)
    n1, v1 = normals_from_depth(depth, K)
    n2, v2 = normals_from_depth(torch.from_numpy(depth).to(device), K)
    np.testing.assert_array_equal(v1, v2.cpu().numpy())
    np.testing.assert_allclose(n1, n2.cpu().numpy(), atol=1e-5, rtol=0)


def test_torch_filters_match_opencv():
    import cv2
    x = np.random.default_rng(0).uniform(0, 1, (23, 31)).astype(np.float32)
    t = torch.from_numpy(x)[None]
    taps = np.asarray(filters.gaussian_taps(1.0, 3), np.float32)
    expected = cv2.sepFilter2D(x, -1, taps, taps, borderType=cv2.BORDER_REFLECT_101)
    np.testing.assert_allclose(filters.gaussian(t, 1.0, 3)[0].numpy(), expected, atol=1e-6)
    lap = cv2.Laplacian(x, cv2.CV_32F, ksize=1, borderType=cv2.BORDER_REFLECT_101)
    np.testing.assert_allclose(filters.laplacian4(t)[0].numpy(), lap, atol=1e-5)


def test_erode_uses_reflect_border():
    import cv2
    mask = np.random.default_rng(3).random((9, 11)) > 0.2
    expected = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REFLECT_101)
    np.testing.assert_array_equal(filters.erode3x3(torch.from_numpy(mask)[None])[0].numpy(), expected.astype(bool))
    assert filters.erode3x3(torch.ones(1, 5, 5, dtype=torch.bool)).all()


def test_gaussian_taps_are_normalised_seven():
    taps = filters.gaussian_taps(1.0, 3)
    assert len(taps) == 7 and sum(taps) == pytest.approx(1.0)


@pytest.mark.parametrize("n", [1, 2, 7, 100, 5000, 200_000])
def test_masked_percentiles_equal_numpy(n):
    rng = np.random.default_rng(n)
    x = np.round(np.abs(rng.standard_normal(n) * 50) + 1).astype(np.float32)  # positive, many ties
    mask = rng.random(n) < 0.7
    mask[0] = True
    x[~mask] = -1.0  # what the CPU kernel treats as invalid
    expected = np.percentile(x[mask], (1, 50, 99))
    np.testing.assert_allclose(valid_percentiles(x[None], (1, 50, 99)), expected, rtol=1e-6, atol=1e-6)
    got = masked_percentiles(torch.from_numpy(x), torch.from_numpy(mask), (1, 50, 99))
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-6)
    assert valid_percentiles(np.zeros((2, 3), np.float32), (1,)) is None
    assert masked_percentiles(torch.zeros(3), torch.zeros(3, dtype=torch.bool), (1,)) is None
