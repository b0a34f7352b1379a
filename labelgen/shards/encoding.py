"""Map encodings of the shard schema: one pass each way (numba), exact where the contract says exact.

flags (uint8 H x W): fields packed at the bits their storage names give (labelgen/shards/codecs.py): a mask
takes one bit, a class map three (code 0..3 = class, 4 = ignore/255). normal: int8 round(127 n).
unit: uint8 round(255 x) of a map in [0, 1], saturated.
"""
from __future__ import annotations

import numba
import numpy as np

from ..spec import IGNORE_CLASS
from .schema import NORMAL_SCALE, UNIT_SCALE

_JIT = {"cache": True, "nogil": True}
CLASS_BITS = 3
_IGNORE_CODE = 4


@numba.njit(**_JIT)
def _pack(planes, shifts, is_class, out):
    for i in range(out.size):
        byte = 0
        for k in range(len(planes)):
            value = planes[k][i]
            if is_class[k] and value >= _IGNORE_CODE:
                value = _IGNORE_CODE
            byte |= value << shifts[k]
        out[i] = byte


@numba.njit(**_JIT)
def _unpack(flags, shifts, is_class, planes):
    for i in range(flags.size):
        byte = flags[i]
        for k in range(len(planes)):
            if is_class[k]:
                code = (byte >> shifts[k]) & 7
                planes[k][i] = code if code < _IGNORE_CODE else IGNORE_CLASS
            else:
                planes[k][i] = (byte >> shifts[k]) & 1


@numba.njit(**_JIT)
def _quantise(values, scale, lo, hi, out):
    for i in range(values.size):
        out[i] = min(max(np.rint(values[i] * scale), lo), hi)


def pack_flags(planes, shifts, is_class) -> np.ndarray:
    """(H, W) maps -> (H, W) uint8 flags: planes[k] at bit shifts[k]; a class plane (is_class[k]: uint8 in
    {0,1,2,3,255}) takes CLASS_BITS bits, a mask plane (bool) one."""
    shape = np.shape(planes[0])
    out = np.empty(shape, np.uint8)
    flat = tuple(np.ascontiguousarray(plane, np.uint8 if cls else bool).reshape(-1).view(np.uint8)
                 for plane, cls in zip(planes, is_class))
    _pack(flat, np.asarray(shifts, np.int64), np.asarray(is_class, np.bool_), out.reshape(-1))
    return out


def unpack_flags(flags: np.ndarray, shifts, is_class) -> list[np.ndarray]:
    """(H, W) uint8 flags -> one (H, W) map per plane: uint8 classes for a class plane, bool for a mask."""
    flags = np.ascontiguousarray(flags)
    planes = tuple(np.empty(flags.shape, np.uint8) for _ in shifts)
    _unpack(flags.reshape(-1), np.asarray(shifts, np.int64), np.asarray(is_class, np.bool_),
            tuple(plane.reshape(-1) for plane in planes))
    return [plane if cls else plane.view(bool) for plane, cls in zip(planes, is_class)]


def quantise_normal(normal: np.ndarray) -> np.ndarray:
    """Unit normals (H, W, 3) float -> int8 round(127 n)."""
    out = np.empty(normal.shape, np.int8)
    _quantise(np.ascontiguousarray(normal, np.float32).reshape(-1), NORMAL_SCALE, -127.0, 127.0, out.reshape(-1))
    return out


def quantise_unit(values: np.ndarray) -> np.ndarray:
    """A map (H, W) float in [0, 1] -> uint8 round(255 x), saturated to [0, 255]."""
    out = np.empty(values.shape, np.uint8)
    _quantise(np.ascontiguousarray(values, np.float32).reshape(-1), UNIT_SCALE, 0.0, 255.0, out.reshape(-1))
    return out
