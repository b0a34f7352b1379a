"""Depth-stability target s* and its valid mask (docs/labels.md section 3, paper eq. 5).

Two kernels, one definition: numpy maps run through numba passes (ops/cpu_kernels.py) and OpenCV's
separable Gaussian and SIMD exp (the CPU path), torch tensors through batched torch ops (the GPU path). tests/ops prove they agree.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

from ..errors import ShapeError
from ..spec import LabelSpec
from . import cpu_kernels, filters
from .kernel_twin import KernelTwin
from .stacking import stack_maps

if TYPE_CHECKING:  # the torch kernels import torch themselves: a CPU run never loads it
    import torch

_INF = float("inf")
_MODES = {"log": 1, "none": 2}
_SQUARE = np.ones((3, 3), np.uint8)


def valid_depth(depth):
    """M = (d > 0) & finite(d) (NaN fails both comparisons). depth: (B, H, W) -> bool (B, H, W)."""
    return (depth > 0) & (depth < _INF)


def _minmax(bounds, spec: LabelSpec) -> tuple[float, float] | None:
    """(p1, 1 / (p99 - p1)) from the percentiles; None when empty or flat (then d_n = 0 on M)."""
    if bounds is None:
        return None
    p_lo, p_hi = bounds
    if p_hi - p_lo <= spec.flat_rel_tol * abs(p_hi):
        return None
    return p_lo, 1.0 / (p_hi - p_lo)


def _stability_cpu(depth: np.ndarray, spec: LabelSpec):
    """s*, stability_valid of one (H, W) float32 map."""
    mode, offset, scale = _MODES.get(spec.normalize, 0), 0.0, 1.0
    if mode == 0:
        bounds = _minmax(PERCENTILES_KERNELS(depth, (spec.percentile_low, spec.percentile_high)), spec)
        mode, (offset, scale) = (3, (0.0, 1.0)) if bounds is None else (0, bounds)
    d_n, weight, valid = np.empty_like(depth), np.empty_like(depth), np.empty(depth.shape, bool)
    cpu_kernels.normalise(depth, mode, offset, scale, d_n, weight, valid)
    taps = np.asarray(filters.gaussian_taps(spec.gauss_sigma, spec.gauss_radius), np.float32)
    numerator = cv2.sepFilter2D(d_n, -1, taps, taps, borderType=cv2.BORDER_REFLECT_101)
    support = cv2.sepFilter2D(weight, -1, taps, taps, borderType=cv2.BORDER_REFLECT_101)
    smooth, response = d_n, weight  # both buffers are free again
    cpu_kernels.smoothed(numerator, support, spec.min_support, smooth)
    cpu_kernels.instability(smooth, -spec.gamma * spec.alpha_d, -spec.gamma * spec.alpha_l, response)
    stability = cv2.addWeighted(cv2.exp(response, dst=response), 1.0 - spec.eps, response, 0.0, spec.eps)
    stable_valid = cv2.erode(valid.view(np.uint8), _SQUARE, borderType=cv2.BORDER_REFLECT_101).view(bool)
    if spec.holes == "unstable":
        stability[~stable_valid] = spec.eps
        stable_valid[:] = True
    return stability, stable_valid


def _stability_torch(depth: torch.Tensor, spec: LabelSpec):
    """s*, stability_valid of (B, H, W) tensors (torch, any device)."""
    import torch

    if min(depth.shape[1:]) <= spec.gauss_radius:
        raise ShapeError(f"maps of {tuple(depth.shape[1:])} px are too small for the torch kernel's reflect "
                         f"padding (needs more than {spec.gauss_radius} px a side)", hint="use the CPU kernel")
    valid = valid_depth(depth)
    if spec.normalize == "minmax":
        d_n = torch.zeros_like(depth)
        for b in range(depth.shape[0]):
            bounds = _minmax(PERCENTILES_KERNELS(depth[b], (spec.percentile_low, spec.percentile_high)), spec)
            if bounds is not None:
                d_n[b] = torch.where(valid[b], ((depth[b] - bounds[0]) * bounds[1]).clip(0.0, 1.0), 0.0)
    else:
        safe = torch.where(valid, depth, 1.0)
        d_n = torch.where(valid, torch.log(safe) if spec.normalize == "log" else safe, 0.0)
    numerator = filters.gaussian(d_n, spec.gauss_sigma, spec.gauss_radius)
    support = filters.gaussian(valid.to(depth.dtype), spec.gauss_sigma, spec.gauss_radius)
    supported = support >= spec.min_support
    smooth = torch.where(supported, numerator / torch.where(supported, support, 1.0), 0.0)
    response = filters.sobel_magnitude(smooth) * (spec.gamma * spec.alpha_d)
    response += filters.laplacian4(smooth).abs() * (spec.gamma * spec.alpha_l)
    stability = torch.exp(-response) * (1.0 - spec.eps) + spec.eps
    stable_valid = filters.erode3x3(valid)
    if spec.holes == "unstable":
        stability = torch.where(stable_valid, stability, spec.eps)
        stable_valid = torch.ones_like(stable_valid)
    return stability, stable_valid


def _stability_batch_cpu(depth: np.ndarray, spec: LabelSpec):
    pairs = [_stability_cpu(np.ascontiguousarray(d, dtype=np.float32), spec) for d in depth]
    return stack_maps([p[0] for p in pairs]), stack_maps([p[1] for p in pairs])


def _percentiles_torch(depth: torch.Tensor, qs) -> list[float] | None:
    from .quantiles import masked_percentiles

    return masked_percentiles(depth, valid_depth(depth), qs)


# percentiles (numpy's 'linear') of the valid values of one (H, W) map: (depth, qs) -> list | None
PERCENTILES_KERNELS = KernelTwin("percentiles", cpu_kernels.valid_percentiles, _percentiles_torch)
# (depth (B, H, W), spec) -> (stability, stability_valid)
STABILITY_KERNELS = KernelTwin("stability", _stability_batch_cpu, _stability_torch)


def depth_stability(depth, spec: LabelSpec | None = None):
    """s* and stability_valid for a batch of depth maps.

    depth: (B, H, W) float numpy array (CPU kernel) or torch tensor (torch kernel), invalid where <= 0
    or not finite. Returns (stability (B, H, W) in [eps, 1], stability_valid (B, H, W) bool), same kind.
    """
    return STABILITY_KERNELS(depth, spec or LabelSpec())
