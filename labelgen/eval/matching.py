"""Mutual nearest-neighbour matching: L2 for float descriptors, Hamming for binary (uint8-packed) ones."""
from __future__ import annotations

import numpy as np

from ..errors import ShapeError


def distance_matrix(desc0: np.ndarray, desc1: np.ndarray) -> np.ndarray:
    """(N,M) distances between descriptors (N,D) and (M,D): Hamming bit counts when both are uint8 (packed
    bits, e.g. ORB), else squared L2. float64: descriptors of an untrained or weak model can be so alike that
    float32 rounding (which depends on memory layout) would decide the nearest neighbour."""
    if desc0.ndim != 2 or desc1.ndim != 2 or desc0.shape[1] != desc1.shape[1]:
        raise ShapeError(f"descriptors must be (N,D) and (M,D) with the same D, got {desc0.shape} and "
                         f"{desc1.shape}")
    binary = desc0.dtype == np.uint8 and desc1.dtype == np.uint8
    if not binary and (desc0.dtype == np.uint8 or desc1.dtype == np.uint8):
        raise ShapeError(f"cannot match binary against float descriptors ({desc0.dtype}, {desc1.dtype})",
                         hint="compare features of the same method")
    if binary:  # squared L2 of the unpacked bits is their Hamming distance (exact in floating point)
        desc0, desc1 = np.unpackbits(desc0, axis=1), np.unpackbits(desc1, axis=1)
    a, b = np.ascontiguousarray(desc0, np.float64), np.ascontiguousarray(desc1, np.float64)
    squares0 = np.einsum("nd,nd->n", a, a)
    squares1 = np.einsum("md,md->m", b, b)
    return np.maximum(squares0[:, None] + squares1[None, :] - 2.0 * (a @ b.T), 0.0)


def mutual_nn(desc0: np.ndarray, desc1: np.ndarray) -> np.ndarray:
    """Index pairs (K,2) int64 (i into desc0, j into desc1) that are each other's nearest neighbour (ties go
    to the lower index)."""
    if len(desc0) == 0 or len(desc1) == 0:
        return np.zeros((0, 2), np.int64)
    distances = distance_matrix(desc0, desc1)
    nearest1 = np.argmin(distances, axis=1)
    nearest0 = np.argmin(distances, axis=0)
    i = np.nonzero(nearest0[nearest1] == np.arange(len(desc0)))[0]
    return np.stack([i, nearest1[i]], axis=1).astype(np.int64)
