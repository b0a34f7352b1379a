"""Stencils shared by the label kernels: Gaussian taps, and torch filters with reflect-101 borders.

The torch filters serve the GPU kernels (torch 'reflect' padding = OpenCV's BORDER_REFLECT_101);
the CPU kernels are OpenCV's sepFilter2D plus ops/cpu_kernels.py. x: (B, H, W) tensors, output on x's device and dtype.
"""
from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the taps are numpy; torch is imported by the torch filters only
    import torch

SOBEL_DERIV = (-1.0, 0.0, 1.0)
SOBEL_SMOOTH = (1.0, 2.0, 1.0)
LAPLACE4 = ((0.0, 1.0, 0.0), (1.0, -4.0, 1.0), (0.0, 1.0, 0.0))


@functools.lru_cache(maxsize=16)
def gaussian_taps(sigma: float, radius: int) -> tuple[float, ...]:
    """Normalised 1-D Gaussian taps, length 2 * radius + 1."""
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    g = np.exp(-0.5 * (x / sigma) ** 2)
    return tuple(g / g.sum())


def _conv(x: torch.Tensor, kernel) -> torch.Tensor:
    """Correlate (B, H, W) with a (kh, kw) kernel, reflect-101 padding."""
    import torch
    import torch.nn.functional as F

    kernel = torch.as_tensor(kernel, dtype=x.dtype, device=x.device)
    kh, kw = kernel.shape
    padded = F.pad(x[:, None], (kw // 2, kw // 2, kh // 2, kh // 2), mode="reflect")
    return F.conv2d(padded, kernel[None, None])[:, 0]


def separable(x: torch.Tensor, taps_x, taps_y) -> torch.Tensor:
    """Correlate each map with the outer product taps_y^T taps_x."""
    return _conv(_conv(x, [list(taps_x)]), [[t] for t in taps_y])


def gaussian(x: torch.Tensor, sigma: float, radius: int) -> torch.Tensor:
    """Gaussian blur, sigma in px, truncated at `radius`."""
    taps = gaussian_taps(float(sigma), int(radius))
    return separable(x, taps, taps)


def sobel_magnitude(x: torch.Tensor) -> torch.Tensor:
    """sqrt(gx^2 + gy^2) with OpenCV's unnormalised 3x3 Sobel kernels."""
    gx = separable(x, SOBEL_DERIV, SOBEL_SMOOTH)
    gy = separable(x, SOBEL_SMOOTH, SOBEL_DERIV)
    return (gx * gx + gy * gy).sqrt()


def laplacian4(x: torch.Tensor) -> torch.Tensor:
    """4-neighbour Laplacian [[0,1,0],[1,-4,1],[0,1,0]]."""
    return _conv(x, LAPLACE4)


def erode3x3(mask: torch.Tensor) -> torch.Tensor:
    """True where the whole 3x3 neighbourhood (reflect-101 at the border) is True. mask: (B, H, W) bool."""
    import torch
    import torch.nn.functional as F

    padded = F.pad(mask[:, None].to(torch.float32), (1, 1, 1, 1), mode="reflect")
    return (-F.max_pool2d(-padded, 3, stride=1))[:, 0] > 0.5
