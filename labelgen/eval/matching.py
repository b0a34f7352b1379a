"""Descriptor matching, chosen with --matcher: mutual nearest neighbours ("mnn"), optionally also passing Lowe's
ratio test ("ratio:R"). L2 for float descriptors, Hamming for binary (uint8-packed) ones."""
from __future__ import annotations

import numpy as np

from ..errors import ConfigError, ShapeError

MATCHER_HELP = "mnn (mutual nearest neighbours) or ratio:R (those that also pass Lowe's ratio test at R, 0 < R <= 1)"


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


def _mutual(distances: np.ndarray) -> np.ndarray:
    nearest1 = np.argmin(distances, axis=1)
    nearest0 = np.argmin(distances, axis=0)
    i = np.nonzero(nearest0[nearest1] == np.arange(len(distances)))[0]
    return np.stack([i, nearest1[i]], axis=1).astype(np.int64)


def mutual_nn(desc0: np.ndarray, desc1: np.ndarray) -> np.ndarray:
    """Index pairs (K,2) int64 (i into desc0, j into desc1) that are each other's nearest neighbour (ties go
    to the lower index)."""
    if len(desc0) == 0 or len(desc1) == 0:
        return np.zeros((0, 2), np.int64)
    return _mutual(distance_matrix(desc0, desc1))


def ratio_matches(desc0: np.ndarray, desc1: np.ndarray, ratio: float) -> np.ndarray:
    """The mutual_nn pairs (K,2) whose nearest distance is below `ratio` times the second nearest (Lowe's test on
    L2 or Hamming distances; with a single candidate there is no second, and the pair is kept)."""
    if len(desc0) == 0 or len(desc1) == 0:
        return np.zeros((0, 2), np.int64)
    distances = distance_matrix(desc0, desc1)
    matches = _mutual(distances)
    if len(desc1) < 2:
        return matches
    binary = desc0.dtype == np.uint8 and desc1.dtype == np.uint8
    two = np.partition(distances[matches[:, 0]], 1, axis=1)[:, :2]
    two = two if binary else np.sqrt(two)
    return matches[two[:, 0] < ratio * two[:, 1]]


class Matcher:
    """A --matcher value: call it with descriptors (N,D), (M,D) for index pairs (K,2); `name` is the spec."""

    def __init__(self, spec: str):
        self.name, self.ratio = spec, None
        if spec.startswith("ratio:"):
            try:
                self.ratio = float(spec.removeprefix("ratio:"))
            except ValueError:
                self.ratio = float("nan")
            if not 0 < self.ratio <= 1:
                raise ConfigError(f"--matcher {spec}: the ratio must be a number in (0, 1]", hint=MATCHER_HELP)
        elif spec != "mnn":
            raise ConfigError(f"unknown matcher {spec!r}", hint=f"use {MATCHER_HELP}")

    def __call__(self, desc0: np.ndarray, desc1: np.ndarray) -> np.ndarray:
        if self.ratio is None:
            return mutual_nn(desc0, desc1)
        return ratio_matches(desc0, desc1, self.ratio)
