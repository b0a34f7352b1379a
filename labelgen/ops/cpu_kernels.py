"""Fused single-pass CPU kernels (numba) for the label math; one image (H, W) at a time.

Each kernel replaces a chain of numpy passes over the image, each memory-bound and each making a temporary
map, with one pass. They run with the GIL released, so dask threads scale. Compiled on first use and
cached on disk (numba cache=True). Semantics are the spec's; tests/ops prove them equal to the torch kernels.
"""
from __future__ import annotations

import math

import numba
import numpy as np

_JIT = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}
_HIST_BINS = 65536


@numba.njit(**_JIT)
def _is_valid(x) -> bool:
    return (x > 0.0) & (x < np.inf)  # NaN fails both; '&' keeps the loops branch-free


@numba.njit(**_JIT)
def _bin_of(b, valid_bits):
    """Histogram bin of one float32 bit pattern: its top 16 bits, or the extra bin when not valid."""
    return np.int64(b >> np.uint32(16)) if (b > 0) & (b < valid_bits) else np.int64(_HIST_BINS)


@numba.njit(**_JIT)
def _bin_histogram(bits, valid_bits):
    """Histogram of positive float32 values by their top 16 bits (IEEE order = value order for x > 0);
    invalid pixels go to the extra last bin. bits: (N,) uint32 view of the map."""
    hist = np.zeros(_HIST_BINS + 1, np.int64)
    for i in range(bits.size):
        b = bits[i]
        hist[_bin_of(b, valid_bits)] += 1
    return hist


@numba.njit(**_JIT)
def _order_stats(bits, valid_bits, ranks):
    """Exact k-th smallest valid value for each k in ranks (sorted int64): the histogram finds each rank's
    bin, one more pass gathers the values of those bins, a sort of that small set finishes."""
    hist = _bin_histogram(bits, valid_bits)
    bins = np.empty(ranks.size, np.int64)
    below = np.empty(ranks.size, np.int64)
    cumulative, b = 0, 0
    for i in range(ranks.size):
        while cumulative + hist[b] <= ranks[i]:
            cumulative += hist[b]
            b += 1
        bins[i], below[i] = b, cumulative
    wanted = np.zeros(_HIST_BINS + 1, np.bool_)
    size = 0
    for i in range(ranks.size):
        if not wanted[bins[i]]:
            wanted[bins[i]] = True
            size += hist[bins[i]]
    members = np.empty(size, np.uint32)
    n = 0
    for i in range(bits.size):
        b = bits[i]
        if wanted[_bin_of(b, valid_bits)]:
            members[n] = b
            n += 1
    members.sort()  # same order as the float values
    out = np.empty(ranks.size, np.int64)
    for i in range(ranks.size):
        offset = 0  # members of wanted bins below this rank's bin come first in the sorted set
        for j in range(bins[i]):
            offset += hist[j] if wanted[j] else 0
        out[i] = members[offset + ranks[i] - below[i]]
    return out


@numba.njit(**_JIT)
def _count_valid(bits, valid_bits):
    n = 0
    for i in range(bits.size):
        n += (bits[i] > 0) & (bits[i] < valid_bits)
    return n


_INF_BITS = np.float32(np.inf).view(np.uint32)  # positive finite floats have 0 < bits < this


def valid_percentiles(depth: np.ndarray, qs) -> list[float] | None:
    """numpy's 'linear' percentiles of the valid (> 0, finite) values of one (H, W) float32 map; None if none."""
    bits = np.ascontiguousarray(depth, np.float32).reshape(-1).view(np.uint32)
    n_valid = _count_valid(bits, _INF_BITS)
    if n_valid == 0:
        return None
    positions = [q / 100.0 * (n_valid - 1) for q in qs]
    ranks = sorted({r for p in positions for r in (math.floor(p), min(math.floor(p) + 1, n_valid - 1))})
    found = _order_stats(bits, _INF_BITS, np.asarray(ranks, np.int64)).astype(np.uint32).view(np.float32)
    stats = dict(zip(ranks, found.astype(np.float64)))
    out = []
    for p in positions:
        k = math.floor(p)
        low, high = stats[k], stats[min(k + 1, n_valid - 1)]
        out.append(float(low + (p - k) * (high - low)))
    return out


@numba.njit(**_JIT)
def normalise(depth, mode, offset, scale, d_n, weight, valid):
    """d_n (spec step 1), the float mask M and the bool mask into d_n, weight, valid (H, W).

    mode 0: clip((d - offset) * scale, 0, 1); 1: log d; 2: d; 3: 0 (flat or empty depth)."""
    H, W = depth.shape
    for v in range(H):
        for u in range(W):
            x = depth[v, u]
            ok = _is_valid(x)
            valid[v, u] = ok
            weight[v, u] = ok
    if mode == 0:
        for v in range(H):
            for u in range(W):
                x = (depth[v, u] - offset) * scale
                d_n[v, u] = min(max(x, 0.0), 1.0) if valid[v, u] else 0.0
    elif mode == 1:
        for v in range(H):
            for u in range(W):
                d_n[v, u] = math.log(depth[v, u]) if valid[v, u] else 0.0
    elif mode == 2:
        for v in range(H):
            for u in range(W):
                d_n[v, u] = depth[v, u] if valid[v, u] else 0.0
    else:
        d_n[:] = 0.0


@numba.njit(**_JIT)
def _reflect(i, n):
    """Reflect-101 index (OpenCV BORDER_REFLECT_101) for one step outside [0, n)."""
    if i < 0:
        return -i if n > 1 else 0
    if i >= n:
        return 2 * n - 2 - i if n > 1 else 0
    return i


@numba.njit(**_JIT)
def smoothed(numerator, support, min_support, out):
    """Normalised convolution D = numerator / support where support >= min_support, else 0. (H, W)."""
    H, W = numerator.shape
    for v in range(H):
        for u in range(W):
            den = support[v, u]
            out[v, u] = numerator[v, u] / (den if den >= min_support else 1.0) * (den >= min_support)


@numba.njit(**_JIT)
def _response_at(D, v, u, vm, vp, um, up, alpha_d, alpha_l):
    gx = (D[vm, up] + 2.0 * D[v, up] + D[vp, up]) - (D[vm, um] + 2.0 * D[v, um] + D[vp, um])
    gy = (D[vp, um] + 2.0 * D[vp, u] + D[vp, up]) - (D[vm, um] + 2.0 * D[vm, u] + D[vm, up])
    lap = abs(D[vm, u] + D[vp, u] + D[v, um] + D[v, up] - 4.0 * D[v, u])
    return alpha_d * math.sqrt(gx * gx + gy * gy) + alpha_l * lap


@numba.njit(**_JIT)
def instability(D, alpha_d, alpha_l, out):
    """out = alpha_d * |Sobel D| + alpha_l * |4-neighbour Laplacian D|, reflect-101 borders. (H, W).
    The interior loop is branch-free (vectorised); only the one-pixel frame takes the reflect path."""
    H, W = D.shape
    for v in range(1, H - 1):
        for u in range(1, W - 1):
            out[v, u] = _response_at(D, v, u, v - 1, v + 1, u - 1, u + 1, alpha_d, alpha_l)
    for v in range(H):
        step = 1 if v == 0 or v == H - 1 else max(W - 1, 1)
        for u in range(0, W, step):
            out[v, u] = _response_at(D, v, u, _reflect(v - 1, H), _reflect(v + 1, H), _reflect(u - 1, W),
                                     _reflect(u + 1, W), alpha_d, alpha_l)


@numba.njit(**_JIT)
def normals_from_depth(depth, fx, fy, cx, cy, nx_out, ny_out, nz_out, normal_valid):
    """Spec section 4 in one branch-free pass (closed form, see ops/normals.py). depth (H, W) -> the normal's
    x, y, z planes (H, W) float32 and normal_valid (H, W) bool; the one-pixel frame and pixels with an
    invalid 4-neighbour get 0 / False."""
    H, W = depth.shape
    for v in (0, H - 1):
        nx_out[v, :] = ny_out[v, :] = nz_out[v, :] = 0.0
        normal_valid[v, :] = False
    for u in (0, W - 1):
        nx_out[:, u] = ny_out[:, u] = nz_out[:, u] = 0.0
        normal_valid[:, u] = False
    for v in range(1, H - 1):
        yn = (v - cy) / fy
        for u in range(1, W - 1):
            right, left = depth[v, u + 1], depth[v, u - 1]
            down, up = depth[v + 1, u], depth[v - 1, u]
            ok = (_is_valid(depth[v, u]) & _is_valid(right) & _is_valid(left) & _is_valid(down) & _is_valid(up))
            zero = np.float32(0.0)
            right, left = (right if ok else zero), (left if ok else zero)
            down, up = (down if ok else zero), (up if ok else zero)
            su, sv = right + left, down + up
            nx = (right - left) * sv * fx
            ny = (down - up) * su * fy
            nz = -(su * sv + nx * ((u - cx) / fx) + ny * yn)
            inv = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz) if ok else 0.0
            nx_out[v, u] = nx * inv
            ny_out[v, u] = ny * inv
            nz_out[v, u] = nz * inv
            normal_valid[v, u] = ok


@numba.njit(**_JIT)
def semantic_vector(classes, normal, normal_valid, weights, weight, vector, sn_valid):
    """semantic_weight = weights[class] (0 for 255), sn_valid = normal_valid & class != 255,
    V* = weight * normal where sn_valid else 0. classes (H, W) u8, normal (H, W, 3), weights (256,) f32.
    Two flat passes (per pixel, then per component) so both vectorise."""
    c_flat, w_flat, ok_flat = classes.reshape(-1), weight.reshape(-1), sn_valid.reshape(-1)
    nv_flat, n_flat, v_flat = normal_valid.reshape(-1), normal.reshape(-1), vector.reshape(-1)
    scale = np.empty(c_flat.size, np.float32)
    for i in range(c_flat.size):
        c = c_flat[i]
        w = weights[c]
        ok = nv_flat[i] & (c != 255)
        w_flat[i] = w
        ok_flat[i] = ok
        scale[i] = w if ok else np.float32(0.0)
    for i in range(c_flat.size):
        s = scale[i]
        v_flat[3 * i] = n_flat[3 * i] * s
        v_flat[3 * i + 1] = n_flat[3 * i + 1] * s
        v_flat[3 * i + 2] = n_flat[3 * i + 2] * s
