"""Homographic adaptation as batched torch (the keypoint stage on a GPU).

The same procedure as labelgen.ops.keypoints, with the same homographies (the same seed gives the same
warps) and the same seen regions (keypoint_warps), on B same-size images at once: all N - 1 warps of all B
images are one grid_sample, one response call (``detector.response_torch``), one masked grid_sample back and a
sum; NMS is a max-pool and top-k is batched. Everything runs on the device and in the dtype of the input; the only
host synchronisation is the final per-image keypoint count.

Differences from the CPU path (both are within 1 px on real texture, see tests/ops/test_keypoints_torch.py):
warped images are not rounded to uint8, and on a plateau (equal maxima within the NMS radius) the first
point in raster order is kept even where the greedy CPU pass would keep a later one of a chain.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from ..errors import ConfigError
from .keypoint_config import KeypointConfig
from .keypoint_responses import get_response
from .keypoint_warps import adaptation
from .keypoints import MIN_RESPONSE, rgb_to_gray


def has_torch_response(detector) -> bool:
    """Whether a response function offers ``response_torch(gray (B, 1, H, W)) -> (B, 1, H, W)`` (else: CPU path)."""
    return callable(getattr(detector, "response_torch", None))


def _sample_grid(homographies: torch.Tensor, h: int, w: int, dtype) -> torch.Tensor:
    """grid_sample grids (N, H, W, 2) (align_corners=True) sampling each pixel (x, y) at H_n @ (x, y, 1),
    computed in ``dtype`` (at least float32: positions are good to ~1e-4 px)."""
    hom = homographies.to(dtype)[:, :, :, None, None]  # (N, 3, 3, 1, 1)
    xs = torch.arange(w, device=hom.device, dtype=dtype)
    ys = torch.arange(h, device=hom.device, dtype=dtype)[:, None]
    x, y, d = (hom[:, i, 0] * xs + (hom[:, i, 1] * ys + hom[:, i, 2]) for i in range(3))  # (N, H, W) each
    scale = 2.0 / max(w - 1, 1), 2.0 / max(h - 1, 1)
    return torch.stack([x / d * scale[0] - 1.0, y / d * scale[1] - 1.0], dim=-1)


def _inside(regions: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """(N, H, W) bool: the pixels inside each region (N, K, 3) f64 of half-planes a x + (b y + c) >= 0,
    evaluated in the CPU kernel's order."""
    xs = torch.arange(w, device=regions.device, dtype=regions.dtype)
    ys = torch.arange(h, device=regions.device, dtype=regions.dtype)[:, None]
    inside = torch.ones((regions.shape[0], h, w), dtype=torch.bool, device=regions.device)
    for k in range(regions.shape[1]):  # K = 8 half-planes, each over all warps and pixels at once
        a, b, c = (regions[:, k, i, None, None] for i in range(3))
        inside &= a * xs + (b * ys + c) >= 0
    return inside


def aggregate_response_torch(gray: torch.Tensor, detector, config: KeypointConfig) -> torch.Tensor:
    """Mean response of ``detector`` over the config's warps of B images (B, 1, H, W) in [0, 1] (float): (B, H, W),
    on gray's device and in its dtype."""
    b, _, h, w = gray.shape
    warps = adaptation(config, (h, w))
    total = detector.response_torch(gray)[:, 0]
    if len(warps.seen) == 0:
        return total
    device, dtype = gray.device, gray.dtype
    positions = torch.promote_types(dtype, torch.float32)
    # inverted on the host: torch.linalg.inv on a GPU synchronises to check for singular matrices
    forward = _sample_grid(torch.as_tensor(np.linalg.inv(warps.homographies[1:]), device=device), h, w,
                           positions).to(dtype)
    back = _sample_grid(torch.as_tensor(warps.homographies[1:], device=device), h, w, positions).to(dtype)
    seen = _inside(torch.as_tensor(warps.seen, device=device), h, w).to(dtype)  # (N - 1, H, W)
    # the B images ride as channels: one grid per warp serves all of them
    warped = F.grid_sample(gray[:, 0].expand(len(seen), b, h, w), forward, mode="bilinear", padding_mode="zeros",
                           align_corners=True)
    response = detector.response_torch(warped.reshape(-1, 1, h, w)).reshape(-1, b, h, w) * seen[:, None]
    total = total + F.grid_sample(response, back, mode="bilinear", padding_mode="zeros", align_corners=True).sum(0)
    count = 1.0 + F.grid_sample(seen[:, None], back, mode="bilinear", padding_mode="zeros",
                                align_corners=True).sum(0)  # (1, H, W)
    return total / count


def nms_top_k_torch(response: torch.Tensor, *, radius: int, top_k: int, threshold: float,
                    border: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """NMS and top-k of B responses (B, H, W): per image xy (N, 2) f32 and scores (N,), strongest first (ties
    in raster order), on the response's device. Same rules as keypoints.nms_top_k."""
    h, w = response.shape[1:]
    inner = torch.zeros_like(response)
    if border * 2 < min(h, w):
        inner[:, border:h - border, border:w - border] = response[:, border:h - border, border:w - border]
    peak = inner.flatten(1).amax(dim=1)
    floor = torch.clamp(threshold * peak, min=MIN_RESPONSE)[:, None, None]
    size = 2 * radius + 1
    pooled = F.max_pool2d(inner[:, None], size, stride=1, padding=radius)[:, 0]
    candidate = (inner >= pooled) & (inner > floor) & (peak > MIN_RESPONSE)[:, None, None]
    # candidates within each other's window have equal scores (a plateau): keep the first in raster order
    index = torch.arange(h * w, device=response.device, dtype=torch.float64).view(1, h, w)
    negative = torch.where(candidate, -index, torch.full_like(index, -np.inf))
    first = -F.max_pool2d(negative[:, None], size, stride=1, padding=radius)[:, 0]
    keep = candidate & (first == index)
    flat_scores = torch.where(keep, inner, torch.full_like(inner, -np.inf)).flatten(1)
    k = top_k or int(keep.flatten(1).sum(dim=1).max())
    values, where = torch.topk(flat_scores, min(max(k, 1), h * w), dim=1)
    # topk does not order ties: raster order first, then a stable sort by score
    where, order = torch.sort(where, dim=1)
    values = torch.gather(values, 1, order)
    values, order = torch.sort(values, dim=1, descending=True, stable=True)
    where = torch.gather(where, 1, order)
    counts = (values > -np.inf).sum(dim=1).tolist()  # the one host synchronisation
    xy = torch.stack([where % w, torch.div(where, w, rounding_mode="floor")], dim=-1).to(torch.float32)
    return [(xy[i, :n], values[i, :n].to(torch.float32)) for i, n in enumerate(counts)]


def detect_keypoints_torch(gray: torch.Tensor, config: KeypointConfig | None = None
                           ) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Keypoint targets of B same-size images (B, 1, H, W) float in [0, 1], H, W >= 2, on their device:
    per image xy (N, 2) f32 pixels and scores (N,) f32."""
    config = config or KeypointConfig()
    detector = get_response(config.detector)
    if not has_torch_response(detector):
        raise ConfigError(f"keypoints.detector={config.detector!r} has no torch response",
                          hint="use the CPU path (labelgen.ops.keypoints.detect_keypoints) or give the response "
                               "function response_torch(gray (B, 1, H, W)) -> (B, 1, H, W)")
    return nms_top_k_torch(aggregate_response_torch(gray, detector, config), radius=config.nms_radius,
                           top_k=config.top_k, threshold=config.threshold, border=config.border)


def detect_keypoints_batch(images: list[np.ndarray], config: KeypointConfig, device) -> list[tuple[np.ndarray, np.ndarray]]:
    """Keypoint targets of same-size RGB uint8 (H, W, 3) images, computed on ``device``: per image numpy
    xy (N, 2) f32 and scores (N,) f32."""
    grays = np.stack([rgb_to_gray(image) for image in images])
    gray = torch.from_numpy(grays).to(device)[:, None].to(torch.float32) / 255.0
    found = detect_keypoints_torch(gray, config)
    counts = np.cumsum([len(scores) for _, scores in found])[:-1]
    xy = torch.cat([xy for xy, _ in found]).cpu().numpy()  # one download for the batch
    scores = torch.cat([scores for _, scores in found]).cpu().numpy()
    return list(zip(np.split(xy, counts), np.split(scores, counts)))
