"""Two-view geometry of pinhole cameras with world-to-camera poses: depth lookup, reprojection,
correspondence validity and the not_search mask. xy pixels, centres at integers; depth = camera z."""
from __future__ import annotations

import numpy as np


def sample_depth(depth: np.ndarray, xy: np.ndarray, max_spread: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear depth at xy (N, 2) of a (H, W) map: z (N,) f64 and ok (N,) bool.

    ok only where xy lies in [0, W-1] x [0, H-1], all 4 neighbours have valid depth (> 0, finite) and
    max / min of the 4 is at most 1 + max_spread, so no lookup blends across a hole, the padding of a
    crop, or a depth edge (a blend there is a point on no surface).
    """
    h, w = depth.shape
    x, y = xy[:, 0].astype(np.float64), xy[:, 1].astype(np.float64)
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    x0 = np.clip(np.floor(np.nan_to_num(x)), 0, max(w - 2, 0)).astype(np.intp)
    y0 = np.clip(np.floor(np.nan_to_num(y)), 0, max(h - 2, 0)).astype(np.intp)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    corners = np.stack([depth[y0, x0], depth[y0, x1], depth[y1, x0], depth[y1, x1]]).astype(np.float64)
    ok = inside & np.all(np.isfinite(corners) & (corners > 0), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ok &= corners.max(axis=0) <= (1.0 + max_spread) * corners.min(axis=0)
    ax, ay = np.clip(x - x0, 0, 1), np.clip(y - y0, 0, 1)
    top = corners[0] * (1 - ax) + corners[1] * ax
    bottom = corners[2] * (1 - ax) + corners[3] * ax
    z = np.where(ok, top * (1 - ay) + bottom * ay, 0.0)
    return z, ok


def reproject(xy0: np.ndarray, z0: np.ndarray, K0: np.ndarray, T0: np.ndarray, K1: np.ndarray,
              T1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels xy0 (N, 2) of view 0 at depth z0 (N,) seen in view 1: xy1 (N, 2) f64 and their z in view 1 (N,).

    T0, T1 (4, 4) world-to-camera; the relative motion is T1 T0^-1 (any invertible T, reflections too).
    Points behind camera 1 get z1 <= 0 and non-finite or meaningless xy1; callers test z1 > 0.
    """
    rays = np.concatenate([xy0, np.ones((len(xy0), 1))], axis=1) @ np.linalg.inv(K0).T
    points0 = rays * z0[:, None]
    relative = T1 @ np.linalg.inv(T0)
    points1 = points0 @ relative[:3, :3].T + relative[:3, 3]
    z1 = points1[:, 2]
    pixels = points1 @ np.asarray(K1, np.float64).T
    with np.errstate(divide="ignore", invalid="ignore"):
        xy1 = pixels[:, :2] / pixels[:, 2:]
    return xy1, z1


def correspondences(xy0: np.ndarray, view0: dict, view1: dict, rel_tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Matches in view 1 of pixels xy0 (N, 2) of view 0: xy1 (N, 2) f32 (0 where invalid) and valid (N,).

    valid: depth valid at the 4 neighbours in view 0, in front of camera 1, inside view 1 with depth
    valid at its 4 neighbours, no depth edge among either 4 (spread <= rel_tol, see sample_depth), and
    |z1 - d1| <= rel_tol * d1 (d1 = view 1's depth there): points occluded in view 1 see a surface
    nearer by more than rel_tol there and fail the last test.
    """
    z0, ok0 = sample_depth(view0["depth"], xy0, rel_tol)
    xy1, z1 = reproject(xy0, z0, view0["K"], view0["pose"], view1["K"], view1["pose"])
    ahead = ok0 & (z1 > 0)
    d1, ok1 = sample_depth(view1["depth"], np.where(ahead[:, None], xy1, -1.0), rel_tol)
    valid = ahead & ok1 & (np.abs(z1 - d1) <= rel_tol * d1)
    return np.where(valid[:, None], xy1, 0.0).astype(np.float32), valid


def not_search_mask(xy1: np.ndarray, valid: np.ndarray, radius: float) -> np.ndarray:
    """(N, N) bool: [i, j] True where valid points i and j have matches within `radius` px in view 1
    (j is too close to i's true match to be a negative). Rows and columns of invalid points are False."""
    x, y = xy1[:, 0], xy1[:, 1]
    dx = x[:, None] - x[None, :]
    dy = y[:, None] - y[None, :]
    near = dx * dx + dy * dy <= radius * radius  # per coordinate: no (N, N, 2) intermediate
    return near & valid[:, None] & valid[None, :]


def grid_points(rng: np.random.Generator, hw: tuple[int, int], grid: tuple[int, int]) -> np.ndarray:
    """One uniformly random point per cell of a grid (rows, cols) over a (H, W) view: (rows*cols, 2) f32 xy
    in [0, W-1) x [0, H-1), row-major over cells."""
    rows, cols = grid
    h, w = hw
    cy, cx = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    jitter = rng.random((rows, cols, 2))
    x = (cx + jitter[..., 0]) * ((w - 1) / cols)
    y = (cy + jitter[..., 1]) * ((h - 1) / rows)
    return np.stack([x, y], axis=-1).reshape(-1, 2).astype(np.float32)
