"""Fused single-pass CPU kernels (numba) of homographic adaptation; one image (H, W) at a time.

Bit-identical across runs, processes, thread schedulers and OpenCV thread counts: every value is computed in a
fixed order without fast-math, and no result depends on memory alignment or on how work is split. (OpenCV's
float warps differ with cv2.setNumThreads, cv2.magnitude with the alignment of its buffers; neither is used.)

Conventions: xy pixel centres at integers, x = column. A region is a (K, 3) f64 array of half-planes
``a x + b y + c >= 0`` (a pixel is inside when it satisfies all K); K = 0 is the whole image.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic, overload

_JIT = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy", "boundscheck": False}

MIN_EIGENVALUE = 0
HARRIS = 1
HARRIS_K = 0.04


@numba.njit(**_JIT)
def _reflect(i, n):
    """OpenCV's BORDER_REFLECT_101 (= torch's 'reflect') index of i in [0, n), for |i| < n."""
    if i < 0:
        return -i
    if i >= n:
        return 2 * n - 2 - i
    return i


@numba.njit(**_JIT)
def _side(region, k, x, y):
    """Value of half-plane k at (x, y); the evaluation order is part of the definition (the torch path uses it)."""
    return region[k, 0] * x + (region[k, 1] * y + region[k, 2])


@numba.njit(**_JIT)
def _inside(region, x, y):
    ok = True
    for k in range(region.shape[0]):
        ok &= _side(region, k, x, y) >= 0.0
    return ok


@numba.njit(**_JIT)
def _row_span(region, y, lo, hi):
    """The x interval [lo, hi) of row y, within [lo, hi), that may be inside ``region``: widened by a pixel."""
    for k in range(region.shape[0]):
        a, rest = region[k, 0], region[k, 1] * y + region[k, 2]
        if a > 0.0:
            lo = max(lo, math.floor(min(max(-rest / a, lo - 2.0), hi + 2.0)) - 1)
        elif a < 0.0:
            hi = min(hi, math.floor(min(max(rest / -a, lo - 2.0), hi + 2.0)) + 2)
        elif rest < 0.0:
            return lo, lo
    return lo, max(lo, hi)


@numba.njit(**_JIT)
def _row_inside(region, y, lo, hi):
    """The exact x interval of row y inside ``region`` (convex, so the inside pixels of a row are contiguous)."""
    lo, hi = _row_span(region, y, lo, hi)
    while lo < hi and not _inside(region, lo, y):
        lo += 1
    while hi > lo and not _inside(region, hi - 1, y):
        hi -= 1
    return lo, hi


@numba.njit(**_JIT)
def sobel_gradients(gray, gx, gy):
    """3x3 Sobel gradients of an (H, W) image (H, W >= 2) into f32 (H, W) gx, gy, reflect-101 borders:
    gx = (up_r - up_l) + 2 (mid_r - mid_l) + (down_r - down_l), gy likewise of down - up. For uint8 input
    every value is an exact integer, equal to cv2.Sobel(gray, cv2.CV_16S, ...), which is faster there."""
    h, w = gray.shape
    two = np.float32(2.0)
    for y in range(h):
        up, mid, down = gray[_reflect(y - 1, h)], gray[y], gray[_reflect(y + 1, h)]
        for x in range(w):
            left, right = _reflect(x - 1, w), _reflect(x + 1, w)
            gx[y, x] = ((np.float32(up[right]) - np.float32(up[left]))
                        + two * (np.float32(mid[right]) - np.float32(mid[left]))
                        + (np.float32(down[right]) - np.float32(down[left])))
            gy[y, x] = ((np.float32(down[left]) - np.float32(up[left]))
                        + two * (np.float32(down[x]) - np.float32(up[x]))
                        + (np.float32(down[right]) - np.float32(up[right])))


def _vertical_sum(p0, p1, p2, q0, q1, q2, dst):
    """dst[x] = p0 q0 + p1 q1 + p2 q2 as f32 (the gradient products of three rows); numba only, compiled per
    gradient dtype (_vertical_sum_typed)."""
    raise TypeError("_vertical_sum is compiled by numba only")


@overload(_vertical_sum, jit_options=_JIT)
def _vertical_sum_typed(p0, p1, p2, q0, q1, q2, dst):
    """Integer gradients (int16 Sobel of a uint8 image) sum in int32, exact, and convert once: the same f32 as
    the f32 sum, whose every term and partial sum is an exact integer below 2^24, but faster, as integer widening
    is cheaper than conversion to f32 (benchmarks/NOTES.md). Float gradients sum in f32 in the order written."""
    if isinstance(p0.dtype, types.Integer):
        def exact(p0, p1, p2, q0, q1, q2, dst):
            for x in range(dst.size):
                # int32 * int32 is int64 in numba; the cast back lets LLVM keep the loop in 32-bit lanes
                dst[x] = np.float32(np.int32(np.int32(p0[x]) * np.int32(q0[x]) + np.int32(p1[x]) * np.int32(q1[x])
                                             + np.int32(p2[x]) * np.int32(q2[x])))
        return exact

    def ordered(p0, p1, p2, q0, q1, q2, dst):
        for x in range(dst.size):
            dst[x] = (np.float32(p0[x]) * np.float32(q0[x]) + np.float32(p1[x]) * np.float32(q1[x])
                      + np.float32(p2[x]) * np.float32(q2[x]))
    return ordered


@numba.njit(**_JIT)
def structure_response(gx, gy, kind, scale, region, box, out):
    """Corner response of the 3x3 structure tensor (a, b; b, c) of (H, W) gradients gx, gy, f32 into (H, W) ``out``.

    gx, gy: int16 or float32 3x3 Sobel gradients (sobel_gradients, or cv2.Sobel CV_16S of a uint8 image); kind:
    MIN_EIGENVALUE ((a + c) - sqrt((a - c)^2 + 4 b^2) = 2 lambda_min, in f32 as OpenCV) or HARRIS (det - 0.04
    trace^2, clipped at 0); scale multiplies the result. Only pixels inside ``region`` and the box (y0, y1, x0, x1)
    get a response; it reads the gradients up to 1 px beyond the box (they need be valid nowhere else). Every other
    pixel of ``out`` is set to 0. The 3x3 sums reflect-101 at the image border, as OpenCV's boxFilter. For
    gradients of a uint8 image every tensor entry is an exact integer (below 2^24): no result depends on the order
    of the sums, and int16 ones (|g| <= 1020 there) are summed in int32.
    """
    h, w = gx.shape
    y0, y1, x0, x1 = box
    scale = np.float32(scale)
    sums = np.empty((3, w + 2), np.float32)  # vertical sums of xx, xy, yy; entry k is column lo - 1 + k
    for y in range(h):
        lo, hi = _row_inside(region, y, x0, x1) if y0 <= y < y1 else (0, 0)
        if lo >= hi:
            out[y] = 0.0
            continue
        out[y, :lo] = 0.0
        out[y, hi:] = 0.0
        up, down = _reflect(y - 1, h), _reflect(y + 1, h)
        c0, c1 = max(lo - 1, 0), min(hi + 1, w)  # the columns read; a column beyond the border is reflected below
        p0, p1, p2 = gx[up, c0:c1], gx[y, c0:c1], gx[down, c0:c1]
        q0, q1, q2 = gy[up, c0:c1], gy[y, c0:c1], gy[down, c0:c1]
        k0, k1, n = c0 - lo + 1, c1 - lo + 1, hi - lo + 2
        _vertical_sum(p0, p1, p2, p0, p1, p2, sums[0, k0:k1])
        _vertical_sum(p0, p1, p2, q0, q1, q2, sums[1, k0:k1])
        _vertical_sum(q0, q1, q2, q0, q1, q2, sums[2, k0:k1])
        for channel in range(3):
            if lo == 0:
                sums[channel, 0] = sums[channel, 2]
            if hi == w:
                sums[channel, n - 1] = sums[channel, n - 3]
        _corner_row(sums[0, :n], sums[1, :n], sums[2, :n], kind, scale, out[y, lo:hi])


@numba.njit(**_JIT)
def _corner_row(sxx, sxy, syy, kind, scale, out):
    """out[x] from the vertical sums of the padded columns x .. x + 2, by a horizontal 3-sum."""
    for x in range(out.size):
        a = sxx[x] + sxx[x + 1] + sxx[x + 2]
        b = sxy[x] + sxy[x + 1] + sxy[x + 2]
        c = syy[x] + syy[x + 1] + syy[x + 2]
        if kind == MIN_EIGENVALUE:
            value = (a + c) - np.sqrt((a - c) * (a - c) + np.float32(4.0) * b * b)
        else:
            value = max(a * c - b * b - np.float32(HARRIS_K) * (a + c) * (a + c), np.float32(0.0))
        out[x] = value * scale


@numba.njit(**_JIT)
def zero_outside(array, region):
    """Set the pixels of (H, W) ``array`` outside ``region`` to 0, in place."""
    h, w = array.shape
    for y in range(h):
        lo, hi = _row_inside(region, y, 0, w)
        array[y, :lo] = 0.0
        array[y, max(lo, hi):] = 0.0


@numba.njit(**_JIT)
def _sample_positions(H, y, columns, ww, wh, index, ax, ay):
    """Bilinear sample positions of the pixels of row y at ``columns`` (f32, exact: columns are < 2^24) under H,
    clamped to the (wh, ww) image: flat index of the top-left neighbour and the two weights. In f32 with one
    division per pixel (positions are good to ~1e-4 px). Vectorised because every integer in the loop is int32:
    AVX2 has no int64 <-> f32 conversion, and with int64 ones the loop ran scalar, ~8x slower (images are < 2^31
    px); the columns are read, not made from the loop's int64 counter, for the same reason."""
    m00, m10, m20 = np.float32(H[0, 0]), np.float32(H[1, 0]), np.float32(H[2, 0])
    bx, by, bw = np.float32(H[0, 1] * y + H[0, 2]), np.float32(H[1, 1] * y + H[1, 2]), np.float32(H[2, 1] * y + H[2, 2])
    right, bottom = np.float32(ww - 1), np.float32(wh - 1)
    last_i, last_j, width = np.int32(ww - 2), np.int32(wh - 2), np.int32(ww)
    for t in range(columns.size):
        x = columns[t]
        inverse = np.float32(1.0) / (m20 * x + bw)
        sx = min(max((m00 * x + bx) * inverse, np.float32(0.0)), right)
        sy = min(max((m10 * x + by) * inverse, np.float32(0.0)), bottom)
        i, j = min(np.int32(sx), last_i), min(np.int32(sy), last_j)  # sx, sy >= 0: the cast is floor
        index[t] = j * width + i
        ax[t], ay[t] = sx - np.float32(i), sy - np.float32(j)


@numba.njit(**_JIT)
def _columns(w):
    """(w,) f32: 0, 1, ..., w - 1 (exact below 2^24), the x of each pixel of a row."""
    return np.arange(w).astype(np.float32)


@numba.njit(**_JIT)
def _add_samples(flat, ww, index, ax, ay, n, total, start, corners):
    """total[start + t] += the bilinear sample t of ``flat``, t < n. The neighbour pairs (left, right) above and
    below are copied into the f32 (2, 2 n) scratch ``corners`` first, one 8-byte load and store each (scalar,
    no SIMD gather pays on most x86), so that the arithmetic loop vectorises."""
    one, below = np.uint64(1), np.uint64(ww)
    above, under = corners[0], corners[1]
    for t in range(n):  # offsets unsigned: no wrap-around code
        i, k = np.uint64(index[t]), 2 * t
        above[k], above[k + 1] = flat[i], flat[i + one]
        under[k], under[k + 1] = flat[i + below], flat[i + below + one]
    out = total[start:start + n]
    for t in range(n):
        k = 2 * t
        upper = above[k] + ax[t] * (above[k + 1] - above[k])
        lower = under[k] + ax[t] * (under[k + 1] - under[k])
        out[t] += upper + ay[t] * (lower - upper)


@intrinsic
def _prefetch(typingctx, array, index):
    """Hint the CPU to fetch the cache line of array[index] (a contiguous 1-D array) into every cache level;
    no effect on any value, and never faults. numba has no prefetch of its own: this emits llvm.prefetch."""
    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        byte_pointer = ir.IntType(8).as_pointer()
        int32 = ir.IntType(32)
        function = builder.module.declare_intrinsic(
            "llvm.prefetch", [byte_pointer], ir.FunctionType(ir.VoidType(), [byte_pointer, int32, int32, int32]))
        read, keep_in_all_caches, data_cache = ir.Constant(int32, 0), ir.Constant(int32, 3), ir.Constant(int32, 1)
        builder.call(function, [builder.bitcast(builder.gep(data, [args[1]]), byte_pointer), read,
                                keep_in_all_caches, data_cache])
        return context.get_dummy_value()
    return numba.types.void(array, index), codegen


@numba.njit(**_JIT)
def _prefetch_samples(flat, ww, index, n):
    """Prefetch the cache lines of the n bilinear samples at ``index`` (both rows each reads): a rotated warp
    reads ``flat`` across its rows, where the hardware prefetcher cannot follow."""
    last = flat.size - 1
    for t in range(0, n, 8):  # a cache line is 16 f32; the samples move about a pixel per pixel
        i = np.int64(index[t])
        _prefetch(flat, i)
        _prefetch(flat, min(i + ww, last))


@numba.njit(**_JIT)
def add_warped_back(warped, H, span, total, segment=2048, ahead=4):
    """total[y, x] += bilinear(warped, H @ (x, y, 1)), for (H, W) f32 arrays, in place.

    ``warped`` (at least 2x2) is given in the frame that H maps to and must be 0 on its outermost pixel
    ring (positions are clamped to the image); only pixels of total inside the region ``span`` are visited,
    so ``span`` must contain every pixel whose sample can be non-zero. Row by row, in segments of at most
    ``segment`` pixels; the sample positions of each segment are made ``ahead`` segments before its samples are
    added, and prefetched then. No result depends on segment or ahead (full rows ran the 15 warps of a
    1600x1194 image some 15 % faster than tiles of 16 x 64 pixels did: benchmarks/NOTES.md).
    """
    h, w = total.shape
    wh, ww = warped.shape
    flat, out = warped.reshape(-1), total.reshape(-1)
    columns = _columns(w)
    slots = ahead + 1
    index = np.empty((slots, segment), np.int32)
    ax = np.empty((slots, segment), np.float32)
    ay = np.empty((slots, segment), np.float32)
    starts, counts = np.zeros(slots, np.int64), np.zeros(slots, np.int64)  # of each slot's segment in total
    corners = np.empty((2, 2 * segment), np.float32)
    made = 0
    for y in range(h):
        lo, hi = _row_span(span, y, 0, w)
        for left in range(lo, hi, segment):
            k = made % slots
            counts[k], starts[k] = min(segment, hi - left), y * w + left
            _sample_positions(H, y, columns[left:left + counts[k]], ww, wh, index[k], ax[k], ay[k])
            _prefetch_samples(flat, ww, index[k], counts[k])
            made += 1
            if made > ahead:
                _add_segment(flat, ww, index, ax, ay, counts, starts, (made - 1 - ahead) % slots, out, corners)
    for m in range(max(made - ahead, 0), made):
        _add_segment(flat, ww, index, ax, ay, counts, starts, m % slots, out, corners)


@numba.njit(**_JIT)
def _add_segment(flat, ww, index, ax, ay, counts, starts, k, out, corners):
    """The samples of the segment in slot k added into ``out`` (add_warped_back)."""
    _add_samples(flat, ww, index[k], ax[k], ay[k], counts[k], out, starts[k], corners)


@numba.njit(**_JIT)
def _moved(region, margin):
    """The half-planes of ``region`` moved inwards by ``margin`` px in Chebyshev distance (outwards if negative)."""
    moved = region.copy()
    for k in range(region.shape[0]):
        moved[k, 2] -= margin * (abs(region[k, 0]) + abs(region[k, 1]))
    return moved


@numba.njit(**_JIT)
def _row_under(region, H, y, lo, hi):
    """(x0, x1) f64, the x range within [lo, hi - 1] of row y whose unclamped positions H @ (x, y, 1) satisfy every
    half-plane of ``region`` (x0 > x1 when none), for an H whose denominator is positive over the row."""
    x0, x1 = float(lo), float(hi - 1)
    bx, by, bw = H[0, 1] * y + H[0, 2], H[1, 1] * y + H[1, 2], H[2, 1] * y + H[2, 2]
    for k in range(region.shape[0]):
        a, b, c = region[k, 0], region[k, 1], region[k, 2]
        slope = a * H[0, 0] + b * H[1, 0] + c * H[2, 0]  # the half-plane times the denominator, linear in x
        offset = a * bx + b * by + c * bw
        if slope > 0.0:
            x0 = max(x0, -offset / slope)
        elif slope < 0.0:
            x1 = min(x1, -offset / slope)
        elif offset < 0.0:
            return 1.0, 0.0
    return x0, x1


@numba.njit(**_JIT)
def add_coverage(seen, H, span, total):
    """total[y, x] += bilinear(mask, H @ (x, y, 1)) over the pixels of ``span``, in place, where mask (the size of
    total) is 1 inside the region ``seen`` and 0 outside: bit for bit what add_warped_back of that mask adds.

    Only pixels whose sample is near the edge of ``seen`` are sampled. Deeper inside than 1.5 px (Chebyshev, in
    the frame H maps to) all four neighbours are 1, so the sample is exactly 1.0; farther outside than 1.5 px it
    is exactly 0. Both ranges of a row come from the half-planes in f64, a pixel narrower than they are.
    """
    h, w = total.shape
    mask_lo, mask_hi = np.empty(h, np.int64), np.empty(h, np.int64)
    for j in range(h):
        mask_lo[j], mask_hi[j] = _row_inside(seen, j, 0, w)
    inner, outer = _moved(seen, 1.5), _moved(seen, -1.5)
    columns = _columns(w)
    index = np.empty(w, np.int32)
    ax = np.empty(w, np.float32)
    ay = np.empty(w, np.float32)
    for y in range(h):
        lo, hi = _row_span(span, y, 0, w)
        if lo >= hi:
            continue
        row = total[y]
        sure, near = (lo, lo), (lo, hi)
        if H[2, 0] * lo + H[2, 1] * y + H[2, 2] > 0.0 and H[2, 0] * (hi - 1) + H[2, 1] * y + H[2, 2] > 0.0:
            x0, x1 = _row_under(inner, H, y, lo, hi)
            sure = (min(max(math.ceil(x0) + 1, lo), hi), min(max(math.floor(x1), lo), hi))
            x0, x1 = _row_under(outer, H, y, lo, hi)
            near = (min(max(math.floor(x0) - 1, lo), hi), min(max(math.ceil(x1) + 2, lo), hi))
        if sure[0] < sure[1]:
            for x in range(sure[0], sure[1]):
                row[x] += np.float32(1.0)
            segments = ((near[0], sure[0]), (sure[1], near[1]))
        else:
            segments = ((near[0], near[1]), (near[1], near[1]))
        for start, stop in segments:
            if start >= stop:
                continue
            _sample_positions(H, y, columns[start:stop], w, h, index, ax, ay)
            for t in range(stop - start):
                i, j = index[t] % w, index[t] // w
                top_left = np.float32(mask_lo[j] <= i < mask_hi[j])
                top_right = np.float32(mask_lo[j] <= i + 1 < mask_hi[j])
                bottom_left = np.float32(mask_lo[j + 1] <= i < mask_hi[j + 1])
                bottom_right = np.float32(mask_lo[j + 1] <= i + 1 < mask_hi[j + 1])
                upper = top_left + ax[t] * (top_right - top_left)
                lower = bottom_left + ax[t] * (bottom_right - bottom_left)
                row[start + t] += upper + ay[t] * (lower - upper)


@numba.njit(**_JIT)
def greedy_nms(ys, xs, order, h, w, radius, top_k):
    """Indices into (ys, xs), visited in ``order``, of points kept by greedy suppression: a point is dropped
    when a kept one is within ``radius`` (Chebyshev); at most top_k kept (0 = no limit)."""
    size = 2 * radius + 1
    taken = np.zeros((h + 2 * radius, w + 2 * radius), np.bool_)
    keep = np.empty(order.size, np.int64)
    n = 0
    for k in order:
        y, x = ys[k], xs[k]
        if taken[y + radius, x + radius]:
            continue
        keep[n] = k
        n += 1
        taken[y:y + size, x:x + size] = True
        if top_k and n == top_k:
            break
    return keep[:n]


@numba.njit(**_JIT)
def local_maxima(response, dilated, floor):
    """Row and column (int64 each) of the pixels with response >= dilated (its window maximum) and
    response > floor, in raster order."""
    h, w = response.shape
    count = 0
    for y in range(h):
        for x in range(w):
            count += (response[y, x] >= dilated[y, x]) & (response[y, x] > floor)
    ys = np.empty(count, np.int64)
    xs = np.empty(count, np.int64)
    n = 0
    for y in range(h):
        for x in range(w):
            if (response[y, x] >= dilated[y, x]) & (response[y, x] > floor):
                ys[n], xs[n] = y, x
                n += 1
    return ys, xs
