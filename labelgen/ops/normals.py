"""Surface normals from depth + K (docs/labels.md section 4), and checks for given normals.

With P = d K^-1 [u, v, 1], Pu = P(u+1) - P(u-1), Pv = P(v+1) - P(v-1) (the spec's 1/2 factors do not
change the direction) and a zero-skew K, the cross product Pv x Pu reduces exactly to

    n ~ (a * sv * fx,  b * su * fy,  -(a * sv * fx * xn + b * su * fy * yn + su * sv))

with a = d(u+1) - d(u-1), b = d(v+1) - d(v-1), su = d(u+1) + d(u-1), sv = d(v+1) + d(v-1),
xn = (u - cx) / fx, yn = (v - cy) / fy (scaled by fx * fy > 0). Then n . P = -d * su * sv < 0 on every
valid pixel, so the spec's flip towards the camera never fires and |Pv x Pu| > 0 always holds there.
Two kernels: numba for numpy maps (CPU, ops/cpu_kernels.py), torch for tensors (GPU); tests prove they agree.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

from . import cpu_kernels
from .kernel_twin import KernelTwin
from .stability import valid_depth
from .stacking import stack_maps
from .tensors import is_tensor

if TYPE_CHECKING:  # the torch kernels import torch themselves: a CPU run never loads it
    import torch


def neighbour_valid(valid: torch.Tensor) -> torch.Tensor:
    """Pixel and its 4 neighbours valid; image-border pixels never are. valid: (B, H, W) bool tensor."""
    out = valid.clone()
    out[:, 1:-1, 1:-1] &= valid[:, 1:-1, 2:] & valid[:, 1:-1, :-2] & valid[:, 2:, 1:-1] & valid[:, :-2, 1:-1]
    out[:, [0, -1]] = False
    out[:, :, [0, -1]] = False
    return out


def _intrinsics(K_b) -> tuple[float, float, float, float]:
    return float(K_b[0, 0]), float(K_b[1, 1]), float(K_b[0, 2]), float(K_b[1, 2])


def _normals_cpu(depth: np.ndarray, K_b):
    """One (H, W) float32 map -> (normal (H, W, 3) float32, normal_valid (H, W) bool)."""
    planes = [np.empty_like(depth) for _ in range(3)]
    valid = np.empty(depth.shape, bool)
    cpu_kernels.normals_from_depth(depth, *_intrinsics(K_b), *planes, valid)
    return cv2.merge(planes), valid


def _normals_torch(depth: torch.Tensor, depth_valid: torch.Tensor, valid: torch.Tensor, K) -> torch.Tensor:
    """(B, H, W) tensors -> normal (B, H, W, 3), 0 where not `valid` (the normal mask)."""
    import torch

    B, H, W = depth.shape
    d = torch.where(depth_valid, depth, 0.0)
    normal = torch.zeros((B, H, W, 3), dtype=depth.dtype, device=depth.device)
    u = torch.arange(1, W - 1, dtype=depth.dtype, device=depth.device)
    v = torch.arange(1, H - 1, dtype=depth.dtype, device=depth.device)[:, None]
    for i in range(B):
        fx, fy, cx, cy = _intrinsics(K[i])
        right, left, down, up = d[i, 1:-1, 2:], d[i, 1:-1, :-2], d[i, 2:, 1:-1], d[i, :-2, 1:-1]
        su, sv = right + left, down + up
        nx = (right - left) * sv * fx
        ny = (down - up) * su * fy
        nz = -(su * sv + nx * ((u - cx) / fx) + ny * ((v - cy) / fy))
        norm = torch.sqrt(nx * nx + ny * ny + nz * nz)
        scale = torch.where(valid[i, 1:-1, 1:-1], 1.0 / torch.where(norm > 0, norm, 1.0), 0.0)
        normal[i, 1:-1, 1:-1] = torch.stack([nx, ny, nz], -1) * scale[..., None]
    return normal


def _normals_batch_cpu(depth: np.ndarray, K):
    parts = [_normals_cpu(np.ascontiguousarray(d, dtype=np.float32), K[i]) for i, d in enumerate(depth)]
    return stack_maps([p[0] for p in parts]), stack_maps([p[1] for p in parts])


def _normals_batch_torch(depth: torch.Tensor, K):
    depth_valid = valid_depth(depth)
    normal_valid = neighbour_valid(depth_valid)
    return _normals_torch(depth, depth_valid, normal_valid, K), normal_valid


# (depth (B, H, W), K (B, 3, 3)) -> (normal (B, H, W, 3), normal_valid (B, H, W))
NORMALS_KERNELS = KernelTwin("normals", _normals_batch_cpu, _normals_batch_torch)


def normals_from_depth(depth, K):
    """Camera-frame unit normals towards the camera.

    depth: (B, H, W) float numpy (OpenCV kernel) or torch (torch kernel); K: (B, 3, 3) zero-skew
    intrinsics on depth's grid. Returns (normal (B, H, W, 3), 0 where invalid; normal_valid (B, H, W) bool).
    """
    return NORMALS_KERNELS(depth, K)


_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


def _normal_valid_cpu(depth: np.ndarray) -> np.ndarray:
    valid = valid_depth(depth)
    out = stack_maps([cv2.erode(v.view(np.uint8), _CROSS, borderType=cv2.BORDER_CONSTANT, borderValue=0).view(bool)
                      for v in valid])
    out[:, [0, -1]] = False
    out[:, :, [0, -1]] = False
    return out


def _normal_valid_torch(depth: torch.Tensor) -> torch.Tensor:
    return neighbour_valid(valid_depth(depth))


# depth (B, H, W) -> normal_valid (B, H, W): the mask of the normals kernels without computing the normals
NORMAL_VALID_KERNELS = KernelTwin("normal_valid", _normal_valid_cpu, _normal_valid_torch)


def normal_valid_from_depth(depth):
    """normal_valid of normals_from_depth without the normals' work: pixel and its 4 neighbours valid, never
    on the image border (a run that does not store depth normals needs only this). depth: (B, H, W) numpy
    or torch -> bool (B, H, W) of the same kind."""
    return NORMAL_VALID_KERNELS(depth)


def _array_module(x):
    if is_tensor(x):
        import torch

        return torch
    return np


def _norm_and_mask(normals):
    norm = _array_module(normals).sqrt((normals * normals).sum(-1))
    return norm, (norm > 1e-3) & (norm < float("inf"))


def given_normal_valid(normals):
    """The mask clean_normals gives, without renormalising: (B, H, W, 3) numpy or torch -> bool (B, H, W)."""
    return _norm_and_mask(normals)[1]


def clean_normals(normals):
    """Renormalise given normals (B, H, W, 3), numpy or torch; zero, tiny or non-finite vectors become invalid.

    Returns (normal (B, H, W, 3) unit or 0, normal_valid (B, H, W) bool).
    """
    xp = _array_module(normals)
    norm, ok = _norm_and_mask(normals)
    scale = xp.where(ok, 1.0 / xp.where(ok, norm, 1.0), 0.0)
    return xp.where(ok[..., None], normals * scale[..., None], 0.0), ok
