"""Integrity checks on read: HDF5 reports a bad Fletcher-32 chunk checksum as an OSError; a sample's small
attributes (name, K, pose, native grid, sources) carry a CRC-32 of their own, checked once per process."""
from __future__ import annotations

import zlib

import numpy as np

# attributes the CRC covers, in this order (absent ones are skipped, so an optional pose is covered too)
CHECKED_ATTRS = ("name", "K", "pose", "native_hw", "sources", "normal_source")


def attrs_crc32(attrs) -> int:
    """CRC-32 over the bytes of a sample group's CHECKED_ATTRS."""
    crc = 0
    for key in CHECKED_ATTRS:
        if key in attrs:
            value = attrs[key]
            data = value.encode() if isinstance(value, str) else np.ascontiguousarray(value).tobytes()
            crc = zlib.crc32(key.encode() + b"=" + data, crc)
    return crc
