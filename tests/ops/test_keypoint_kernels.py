import hashlib

import cv2
import numpy as np
import pytest

from labelgen.ops import keypoint_kernels as kk
from labelgen.ops.keypoint_config import KeypointConfig
from labelgen.ops.keypoint_responses import sobel_gradients
from labelgen.ops.keypoint_warps import _polygon_region, adaptation

WHOLE = np.zeros((0, 3))


def random_gray(h=37, w=53, seed=0):
    return (np.random.default_rng(seed).random((h, w)) * 255).astype(np.uint8)


def inside_mask(region, h, w):
    """(H, W) f32: 1 inside ``region``, 0 outside."""
    mask = np.zeros((h, w), np.float32)
    for y in range(h):
        lo, hi = kk._row_inside(region, y, 0, w)
        mask[y, lo:hi] = 1.0
    return mask


def full_box(gray):
    return np.array([0, gray.shape[0], 0, gray.shape[1]])


def response(gray, kind, scale=1.0, region=WHOLE, box=None):
    out = np.full(gray.shape, np.nan, np.float32)
    kk.structure_response(*sobel_gradients(gray), kind, scale, region, full_box(gray) if box is None else np.asarray(box),
                          out)
    return out


def test_sobel_gradients_are_opencvs_and_exact_for_uint8():
    gray = random_gray()
    gx, gy = np.empty(gray.shape, np.float32), np.empty(gray.shape, np.float32)
    kk.sobel_gradients(gray, gx, gy)  # the f32 kernel on uint8 input: exact integers
    for ours, dx, dy in ((gx, 1, 0), (gy, 0, 1)):
        np.testing.assert_array_equal(ours, cv2.Sobel(gray, cv2.CV_16S, dx, dy, ksize=3))
    fx, fy = sobel_gradients(gray.astype(np.float32) / 255.0)
    np.testing.assert_allclose(fx, cv2.Sobel(gray.astype(np.float32) / 255.0, cv2.CV_32F, 1, 0), atol=1e-5)
    np.testing.assert_allclose(fy, cv2.Sobel(gray.astype(np.float32) / 255.0, cv2.CV_32F, 0, 1), atol=1e-5)


@pytest.mark.parametrize("pattern", ["random", "extreme"])
def test_int16_and_float_gradients_of_a_uint8_image_give_the_same_bits(pattern):
    # int16 gradients are summed in int32 and f32 ones in f32: equal while every sum is exact. "extreme" is 2x2
    # blocks of 0 and 255, whose gradients reach +-1020 and tensor sums 9 * 1020^2, the most a uint8 image has
    blocks = np.random.default_rng(3).integers(0, 2, (19, 27)).astype(np.uint8) * 255
    gray = random_gray() if pattern == "random" else np.kron(blocks, np.ones((2, 2), np.uint8))
    gx, gy = np.empty(gray.shape, np.float32), np.empty(gray.shape, np.float32)
    kk.sobel_gradients(gray, gx, gy)
    if pattern == "extreme":
        assert np.abs(gx).max() == np.abs(gy).max() == 1020
    for kind in (kk.MIN_EIGENVALUE, kk.HARRIS):
        from_float = np.empty(gray.shape, np.float32)
        kk.structure_response(gx, gy, kind, 1.0, WHOLE, full_box(gray), from_float)
        np.testing.assert_array_equal(response(gray, kind), from_float)


@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_structure_response_matches_opencv_everywhere_including_borders(dtype):
    gray8 = random_gray()
    gray = gray8 if dtype == np.uint8 else gray8.astype(np.float32) / 255.0
    scale = 1 / 255.0**2 if dtype == np.uint8 else 1.0
    reference = cv2.cornerMinEigenVal(gray8.astype(np.float32) / 255.0, 3, 3) * 288
    np.testing.assert_allclose(response(gray, kk.MIN_EIGENVALUE, scale), reference, rtol=2e-3, atol=1e-6)
    harris = np.maximum(cv2.cornerHarris(gray8.astype(np.float32) / 255.0, 3, 3, 0.04), 0)
    ours = response(gray, kk.HARRIS, scale**2 / 12.0**4)
    np.testing.assert_allclose(ours, harris, rtol=2e-3, atol=1e-4 * harris.max())


def test_region_and_box_limit_the_response_and_zero_the_rest():
    gray = random_gray(40, 60)
    quad = np.array([[10.0, 3.0], [55.0, 8.0], [50.0, 36.0], [4.0, 30.0]])
    region = _polygon_region(quad, 2.0)
    box = (5, 33, 8, 50)
    full = response(gray, kk.MIN_EIGENVALUE)
    limited = response(gray, kk.MIN_EIGENVALUE, region=region, box=box)
    expected = np.zeros_like(full)
    inside = inside_mask(region, *gray.shape).astype(bool)
    inside[:box[0]], inside[box[1]:], inside[:, :box[2]], inside[:, box[3]:] = False, False, False, False
    expected[inside] = full[inside]
    np.testing.assert_array_equal(limited, expected)
    assert inside.sum() > 500


def test_polygon_region_erodes_in_chebyshev_distance():
    square = np.array([[10.0, 10.0], [30.0, 10.0], [30.0, 30.0], [10.0, 30.0]])
    mask = inside_mask(_polygon_region(square, 3.0), 40, 40)
    ys, xs = np.nonzero(mask)
    assert (xs.min(), xs.max(), ys.min(), ys.max()) == (13, 27, 13, 27)
    grown = inside_mask(_polygon_region(square[::-1], -1.0), 40, 40)  # either orientation
    assert grown.sum() == 23 * 23
    mask[ys, xs] = 0
    kk.zero_outside(mask, WHOLE)  # nothing to zero: the whole image is inside
    assert mask.sum() == 0


def warped_back_reference(array, H, total):
    back = cv2.warpPerspective(array, H, total.shape[::-1], flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    return total + back


def ringed(h, w, seed=0):
    array = np.random.default_rng(seed).random((h, w)).astype(np.float32)
    array[0], array[-1], array[:, 0], array[:, -1] = 0, 0, 0, 0
    return array


def test_add_warped_back_matches_opencv_and_its_span_and_segments_change_no_bit():
    h, w = 90, 120
    config = KeypointConfig(num_homographies=6, seed=2)
    warps = adaptation(config, (h, w))
    array = ringed(h, w)
    for H, span in zip(warps.homographies[1:], warps.spans):
        start = np.random.default_rng(1).random((h, w)).astype(np.float32)
        everywhere, spanned = start.copy(), start.copy()
        kk.add_warped_back(array, H, WHOLE, everywhere)
        kk.add_warped_back(array, H, span, spanned)
        np.testing.assert_allclose(everywhere, warped_back_reference(array, H, start), atol=2e-3)
        np.testing.assert_array_equal(spanned, everywhere)
        for segment, ahead in ((7, 0), (5, 3), (1, 1), (64, 200)):  # a row in pieces; more ahead than segments
            segmented = start.copy()
            kk.add_warped_back(array, H, span, segmented, segment, ahead)
            np.testing.assert_array_equal(segmented, everywhere)


# add_warped_back's output below as a5e6d77's kernel computed it (issue 32.3: speed-ups keep every bit)
ADD_WARPED_BACK_SHA256 = "a7eca06dd6e550cf8190e0b2b658784814fba27b6a696629159028d18bdad375"


def test_add_warped_back_keeps_its_bits():
    """Plain IEEE f32 without fast-math or fused multiply-adds: the digest holds on any machine."""
    array, total = ringed(70, 90, seed=7), np.random.default_rng(8).random((70, 90)).astype(np.float32)
    for H in (np.array([[0.93, -0.31, 12.5], [0.28, 0.97, -6.25], [1.1e-4, -2.3e-4, 1.0]]),
              np.array([[1.21, 0.05, -9.0], [-0.07, 1.18, -4.5], [-3.1e-4, 1.7e-4, 1.02]])):
        kk.add_warped_back(array, H, WHOLE, total)
    assert hashlib.sha256(total.tobytes()).hexdigest() == ADD_WARPED_BACK_SHA256


def test_kernels_do_not_depend_on_memory_alignment():
    gray = random_gray(50, 70)
    array = ringed(50, 70)
    H = adaptation(KeypointConfig(num_homographies=2), (50, 70)).homographies[1]
    results = []
    for offset in range(0, 64, 4):  # byte offsets of the same data: cv2.magnitude differed across these
        raw = np.zeros(gray.size * 4 + 64, np.uint8)
        view = raw[offset:offset + array.nbytes].view(np.float32).reshape(array.shape)
        view[...] = array
        total = np.zeros_like(array)
        kk.add_warped_back(view, H, WHOLE, total)
        results.append((response(np.ascontiguousarray(gray), kk.MIN_EIGENVALUE), total))
    for r, t in results[1:]:
        np.testing.assert_array_equal(r, results[0][0])
        np.testing.assert_array_equal(t, results[0][1])


def test_local_maxima_and_greedy_nms():
    response = np.zeros((6, 8), np.float32)
    response[1, 2], response[1, 3], response[4, 6] = 5.0, 5.0, 3.0  # a two-pixel plateau and a peak
    dilated = cv2.dilate(response, np.ones((3, 3), np.uint8))
    ys, xs = kk.local_maxima(response, dilated, 1.0)
    assert list(zip(ys, xs)) == [(1, 2), (1, 3), (4, 6)]
    order = np.argsort(-response[ys, xs], kind="stable")
    assert list(kk.greedy_nms(ys, xs, order, 6, 8, 1, 0)) == [0, 2]
    assert list(kk.greedy_nms(ys, xs, order, 6, 8, 1, 1)) == [0]


@pytest.mark.parametrize("config", [KeypointConfig(num_homographies=9, seed=4),
                                    KeypointConfig(num_homographies=9, seed=1, max_perspective=0.3,
                                                   max_rotation_deg=80.0, scale_range=(0.4, 2.5))])
@pytest.mark.parametrize("hw", [(61, 83), (120, 90), (7, 300)])
def test_add_coverage_is_the_warped_back_mask_bit_for_bit(config, hw):
    warps = adaptation(config, hw)
    for H, seen, span in zip(warps.homographies[1:], warps.seen, warps.spans):
        start = 1.0 + np.random.default_rng(0).random(hw).astype(np.float32)
        dense, fast = start.copy(), start.copy()
        kk.add_warped_back(inside_mask(seen, *hw), H, span, dense)
        kk.add_coverage(seen, H, span, fast)
        np.testing.assert_array_equal(fast, dense)
