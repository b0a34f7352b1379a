"""Map encodings of the shard schema (numba passes), exact where the contract says exact.

flags (uint8 H x W): fields packed at the bits their storage names give (labelgen/shards/codecs.py): a class
map in bits 0-2 (code 0..3 = class, 4 = ignore/255), each mask one bit of 3-7. normal: int8 round(127 n).
unit: uint8 round(255 x) of a map in [0, 1], saturated.
"""
from __future__ import annotations

import numba
import numpy as np

from ..spec import IGNORE_CLASS
from .schema import NORMAL_SCALE, UNIT_SCALE

_JIT = {"cache": True, "nogil": True}
_IGNORE_CODE = 4


@numba.njit(**_JIT)
def _pack_classes(classes, out):
    for i in range(out.size):
        value = classes[i]
        out[i] |= value if value < _IGNORE_CODE else np.uint8(_IGNORE_CODE)


@numba.njit(**_JIT)
def _pack_mask(mask, bit_value, out):
    for i in range(out.size):
        out[i] |= bit_value if mask[i] else np.uint8(0)


@numba.njit(**_JIT)
def _unpack_classes(flags, out):
    for i in range(flags.size):
        code = flags[i] & 7
        out[i] = code if code < _IGNORE_CODE else IGNORE_CLASS


@numba.njit(**_JIT)
def _unpack_mask(flags, bit_value, out):
    for i in range(flags.size):
        out[i] = (flags[i] & bit_value) != 0


@numba.njit(**_JIT)
def _quantise(values, scale, lo, hi, out):
    for i in range(values.size):
        out[i] = min(max(np.rint(values[i] * scale), lo), hi)


def pack_flags(classes: np.ndarray | None, masks: dict[int, np.ndarray], shape) -> np.ndarray:
    """(H, W) uint8 flags of `shape`: the class map (uint8 in {0,1,2,3,255}, or None) in bits 0-2 and each
    bool mask (H, W) at its bit (masks: bit -> mask, bits 3-7)."""
    out = np.zeros(shape, np.uint8)
    if classes is not None:
        _pack_classes(np.ascontiguousarray(classes, np.uint8).reshape(-1), out.reshape(-1))
    for bit, mask in masks.items():
        _pack_mask(np.ascontiguousarray(mask, bool).reshape(-1), np.uint8(1 << bit), out.reshape(-1))
    return out


def unpack_classes(flags: np.ndarray) -> np.ndarray:
    """(H, W) uint8 flags -> the class map in bits 0-2, (H, W) uint8 in {0,1,2,3,255}."""
    flags = np.ascontiguousarray(flags)
    out = np.empty(flags.shape, np.uint8)
    _unpack_classes(flags.reshape(-1), out.reshape(-1))
    return out


def unpack_mask(flags: np.ndarray, bit: int) -> np.ndarray:
    """(H, W) uint8 flags -> the bool mask (H, W) at `bit`."""
    flags = np.ascontiguousarray(flags)
    out = np.empty(flags.shape, bool)
    _unpack_mask(flags.reshape(-1), np.uint8(1 << bit), out.reshape(-1))
    return out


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
