"""What the read-side integrity checks cost: windowed reads (400x400, as the trainer does) of the same shard with
Fletcher-32 chunk checksums (as labelgen writes it) and of a copy without them, interleaved in one process.
The attribute CRC-32 is checked once per sample per process (cached), so it is timed separately.

  python benchmarks/integrity_cost.py [--samples 8] [--reads 200]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import h5py
import numpy as np

from labelgen import compute_labels
from labelgen.shards.integrity import attrs_crc32
from labelgen.shards.jpeg_tiles import decode_window
from labelgen.shards.schema import filter_kwargs
from labelgen.shards.writer import ShardWriter


def _sample(k: int, hw=(768, 1024)) -> dict:
    rng = np.random.default_rng(k)
    v, u = np.mgrid[:hw[0], :hw[1]]
    depth = (5 + np.sin(u / 40.0) + np.cos(v / 30.0) + rng.normal(0, 0.01, hw)).astype(np.float32)
    K = np.array([[800.0, 0, hw[1] / 2], [0, 800.0, hw[0] / 2], [0, 0, 1]])
    classes = np.where(v > 600, 255, u // 200 % 4).astype(np.uint8)
    image = cv2.GaussianBlur(rng.integers(0, 256, (*hw, 3), dtype=np.uint8), (5, 5), 0)
    return {"name": f"s{k}", "image": image, "depth": depth, "K": K, "pose": np.eye(4),
            **compute_labels(depth, K, classes=classes)}


def _without_checksums(src: Path, dst: Path) -> None:
    """The same file, every chunked dataset rewritten with its chunks and codec but no Fletcher-32."""
    with h5py.File(src) as a, h5py.File(dst, "w") as b:
        for key, value in a.attrs.items():
            b.attrs[key] = value
        for name, group in a["samples"].items():
            out = b.create_group(f"samples/{name}")
            for key, value in group.attrs.items():
                out.attrs[key] = value
            for key, ds in group.items():
                codec = filter_kwargs("zstd", ds.dtype.kind) if ds.compression else {}
                out.create_dataset(key, data=ds[...], chunks=ds.chunks, **codec)


def _window_read(handle: h5py.File, k: int, y0: int, x0: int) -> None:
    g = handle[f"samples/{k:05d}"]
    for key in ("depth", "flags", "stability", "normal"):
        g[key][y0:y0 + 400, x0:x0 + 400]
    decode_window(g["image"][...], g["image_tiles"][...], (y0, x0, 400, 400))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--reads", type=int, default=200)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        checked, plain = Path(tmp) / "checked.h5", Path(tmp) / "plain.h5"
        with ShardWriter(checked, {}) as writer:
            for k in range(args.samples):
                writer.add(_sample(k))
            writer.commit()
        _without_checksums(checked, plain)
        rng = np.random.default_rng(0)
        spots = [(int(rng.integers(args.samples)), int(rng.integers(0, 368)), int(rng.integers(0, 624)))
                 for _ in range(args.reads)]
        times = {"fletcher32": 0.0, "none": 0.0}
        with h5py.File(checked) as a, h5py.File(plain) as b:
            for k, y0, x0 in spots:   # interleaved, so load on the machine hits both alike
                for label, handle in (("fletcher32", a), ("none", b)):
                    t0 = time.perf_counter()
                    _window_read(handle, k, y0, x0)
                    times[label] += time.perf_counter() - t0
            t0 = time.perf_counter()
            for k in range(args.samples):
                attrs_crc32(a[f"samples/{k:05d}"].attrs)
            crc_ms = (time.perf_counter() - t0) / args.samples * 1e3
        per = {k: v / args.reads * 1e3 for k, v in times.items()}
        print(f"400x400 window read + image decode, 1024x768 samples, {args.reads} reads:")
        print(f"  with Fletcher-32    {per['fletcher32']:.2f} ms")
        print(f"  without checksums   {per['none']:.2f} ms")
        print(f"  ratio               {per['fletcher32'] / per['none']:.3f}x")
        print(f"  attribute CRC-32    {crc_ms:.3f} ms per sample, once per process")
        print(f"  file sizes          {checked.stat().st_size / 1e6:.2f} MB vs {plain.stat().st_size / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
