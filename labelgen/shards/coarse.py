"""The coarse depth grid stored beside each depth map, for cheap pair sampling (its intrinsics:
ops.camera.Camera.subsampled)."""
from __future__ import annotations


def coarse_grid(depth, stride: int):
    """The coarse grid: full pixels (stride i + stride // 2, stride j + stride // 2), the cells' centres."""
    return depth[stride // 2::stride, stride // 2::stride]

