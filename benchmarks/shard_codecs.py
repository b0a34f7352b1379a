"""Shard codec choice: size and write/read time of depth (float32) and normals (int8) per HDF5 filter, and the
flags byte's pack / unpack (semantic + normal_valid + stability_valid) in memory.

Run: python benchmarks/shard_codecs.py
A noisy 1600x1200 MegaDepth-like depth (30 % holes, MVS noise) and smooth int8 normals, 128 x 128 chunks.
"""
from __future__ import annotations

import os
import tempfile
import time
import timeit
from typing import get_args

import h5py
import numpy as np

from labelgen.shards.encoding import pack_flags, unpack_classes, unpack_mask
from labelgen.shards.schema import Compression, filter_kwargs


def maps(h=1200, w=1600, seed=0):
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    depth = (10 + 0.004 * u + 2 * np.sin(u / 90) * np.cos(v / 70) + rng.normal(0, 0.05, (h, w))).astype(np.float32)
    depth[: h // 4] = 0
    depth[rng.random((h, w)) < 0.3] = 0
    n = np.stack([np.sin(u / 200), np.cos(v / 150), -np.ones_like(u)], -1) + rng.normal(0, 0.05, (h, w, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return {"depth": depth, "normal": np.rint(n * 127).astype(np.int8)}


def main():
    arrays = maps()
    print(f"{'codec':6} {'map':7} {'MB':>6} {'write ms':>9} {'read ms':>8}")
    for codec in get_args(Compression):
        for key, array in arrays.items():
            path = tempfile.mktemp(suffix=".h5")
            chunks = (128, 128) + array.shape[2:]
            start = time.perf_counter()
            with h5py.File(path, "w") as out:
                out.create_dataset(key, data=array, chunks=chunks, **filter_kwargs(codec, array.dtype.kind))
            written = time.perf_counter() - start
            start = time.perf_counter()
            with h5py.File(path, "r") as src:
                src[key][...]
            read = time.perf_counter() - start
            print(f"{codec:6} {key:7} {os.path.getsize(path) / 1e6:6.2f} {written * 1e3:9.0f} {read * 1e3:8.0f}")
            os.remove(path)
    flags_times(arrays["depth"] > 0)


def flags_times(valid: np.ndarray, repeats: int = 5) -> None:
    """Best-of-`repeats` ms of packing a class map and two masks into the flags byte, and of unpacking them."""
    classes = np.random.default_rng(1).choice(np.array([0, 1, 2, 3, 255], np.uint8), valid.shape)
    masks = {3: valid, 4: ~valid}
    flags = pack_flags(classes, masks, valid.shape)  # also compiles / loads the kernels
    unpack = lambda: (unpack_classes(flags), unpack_mask(flags, 3), unpack_mask(flags, 4))
    unpack()
    best = {name: min(timeit.repeat(fn, number=5, repeat=repeats)) / 5 * 1e3
            for name, fn in (("pack", lambda: pack_flags(classes, masks, valid.shape)), ("unpack", unpack))}
    print(f"flags byte {valid.shape[1]}x{valid.shape[0]}: pack {best['pack']:.2f} ms, unpack {best['unpack']:.2f} ms")


if __name__ == "__main__":
    main()
