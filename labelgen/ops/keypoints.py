"""Keypoint targets for L_det by homographic adaptation (SuperPoint, DeTone et al. 2018, section 5): the
aggregation of a response function over the warps, NMS and top-k.

The procedure is SuperPoint's: warp the image by N random homographies (the first is the identity), run the
detector's dense response (keypoint_responses) on each warp, warp each response back to the original frame,
average over the warps that see a pixel (keypoint_warps), then NMS and top-k. Deterministic for a given seed:
the homographies depend on the seed and the image size only. The config is keypoint_config.KeypointConfig.

Conventions: xy are pixel coordinates with pixel centres at integers (OpenCV), x = column.

This module is the CPU path: warped images are OpenCV uint8 warps with OpenCV's integer Sobel gradients, the
built-in responses and the warps back are fused numba kernels (keypoint_kernels); bit-identical across
runs, processes and thread counts.
keypoints_torch runs the same adaptation batched on a GPU for response functions with a torch response.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..errors import ShapeError
from . import keypoint_kernels as kernels
from .keypoint_config import KeypointConfig
from .keypoint_responses import KeypointResponse, StructureTensorResponse, get_response, uint8_sobel
from .keypoint_warps import adaptation, coverage_weight

# aggregated responses at or below this are flat image, never keypoints
MIN_RESPONSE = 1e-8


def aggregate_response(gray: np.ndarray, detector: KeypointResponse, config: KeypointConfig) -> np.ndarray:
    """Mean response of ``detector`` over the config's warps of a uint8 (H, W) image (H, W >= 2), in its frame:
    (H, W) f32, 0 where no warp sees it. Warped images are uint8 (OpenCV's uint8 warps, unlike its float
    ones, do not depend on cv2.setNumThreads); built-in responses then run fused over the seen box only."""
    h, w = gray.shape
    warps = adaptation(config, (h, w))
    fused = isinstance(detector, StructureTensorResponse)
    # the fused response is a new f32 array; a user response function's may be a view or another dtype
    total = detector.response(gray) if fused else np.array(detector.response(gray / np.float32(255.0)), np.float32)
    warped = np.zeros_like(gray)
    response = np.empty_like(total)
    if fused:
        gx, gy = np.empty((h, w), np.int16), np.empty((h, w), np.int16)
        scale = detector.scale_for(gray.dtype)
    for H, seen, box, span in zip(warps.homographies[1:], warps.seen, warps.boxes, warps.spans):
        if fused:
            # the response of the box reads gradients 1 px and pixels 2 px beyond it; the rest is not read
            y0, y1, x0, x1 = max(box[0] - 2, 0), min(box[1] + 2, h), max(box[2] - 2, 0), min(box[3] + 2, w)
            shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
            cv2.warpPerspective(gray, shift @ H, (x1 - x0, y1 - y0), dst=warped[y0:y1, x0:x1],
                                flags=cv2.INTER_LINEAR, borderValue=0)
            uint8_sobel(warped[y0:y1, x0:x1], gx[y0:y1, x0:x1], gy[y0:y1, x0:x1])
            kernels.structure_response(gx, gy, detector.kind, scale, seen, box, response)
        else:
            cv2.warpPerspective(gray, H, (w, h), dst=warped, flags=cv2.INTER_LINEAR, borderValue=0)
            response[:] = detector.response(warped / np.float32(255.0))
            kernels.zero_outside(response, seen)  # responses at the warp's own edge are artefacts of the fill
        kernels.add_warped_back(response, H, span, total)
    return cv2.multiply(total, coverage_weight(config, (h, w)), dst=total)


def nms_top_k(response: np.ndarray, *, radius: int, top_k: int, threshold: float,
              border: int) -> tuple[np.ndarray, np.ndarray]:
    """Greedy NMS on a (H, W) response: xy (N, 2) f32 and scores (N,) f32, strongest first.

    Kept points are more than ``radius`` apart in Chebyshev distance (ties broken by raster order);
    scores > threshold * max(response); none within ``border`` px of the image edge.
    """
    h, w = response.shape
    inner = np.zeros_like(response)
    if border * 2 < min(h, w):
        inner[border:h - border, border:w - border] = response[border:h - border, border:w - border]
    peak = inner.max(initial=0.0)
    if peak <= MIN_RESPONSE:
        return _no_keypoints()
    size = 2 * radius + 1
    ys, xs = kernels.local_maxima(inner, cv2.dilate(inner, np.ones((size, size), np.uint8)),
                                  max(threshold * peak, MIN_RESPONSE))
    scores = inner[ys, xs]
    # few candidates survive the max filter; only plateaus need the greedy pass
    keep = kernels.greedy_nms(ys, xs, np.argsort(-scores, kind="stable"), h, w, radius, top_k)
    return np.stack([xs[keep], ys[keep]], axis=1).astype(np.float32), scores[keep].astype(np.float32)


def rgb_to_gray(image: np.ndarray) -> np.ndarray:
    """uint8 (H, W) gray of an RGB uint8 (H, W, 3) image; ShapeError otherwise."""
    if not (isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8):
        got = f"{image.dtype} {image.shape}" if isinstance(image, np.ndarray) else type(image).__name__
        raise ShapeError(f"detect_keypoints needs an RGB uint8 (H, W, 3) image, got {got}")
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


def _no_keypoints() -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((0, 2), np.float32), np.zeros((0,), np.float32)


def detect_keypoints(image: np.ndarray, config: KeypointConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Keypoint targets of one RGB image (H, W, 3) uint8 on the CPU: xy (N, 2) f32 pixels and scores (N,) f32.
    Bit-identical across runs, processes and thread counts."""
    config = config or KeypointConfig()
    gray = rgb_to_gray(image)
    detector = get_response(config.detector)
    if min(gray.shape) < 2:
        return _no_keypoints()
    return nms_top_k(aggregate_response(gray, detector, config), radius=config.nms_radius, top_k=config.top_k,
                     threshold=config.threshold, border=config.border)
