"""Pairs/s per worker at 400x400: PairDataset over shards vs over an on-the-fly source that reads the raw
jpg + h5 and computes the labels per sample (what LiftFeat and SFD2 do), in the same run, one process.

  python benchmarks/pair_loading.py --demo     # synthetic 1200x1600 MegaDepth tree, shards by `labelgen run` (1024)
  python benchmarks/pair_loading.py --data OUT --raw ROOT        # shards of `labelgen run` + its MegaDepth root
  python benchmarks/pair_loading.py --demo --keep DIR             # keep the tree and shards; reuse with --data/--raw

With --data/--raw the on-the-fly loader indexes ROOT with labelgen.io.megadepth.index_megadepth and uses the
pairs both sides share. OpenCV and torch run single-threaded and malloc keeps freed memory, as in a DataLoader
worker of labelgen.train.make_loader, so the numbers are per core. Each loader is timed --repeats times,
interleaved (the machine may be shared): median and range of the wall-clock rate, and the rate per CPU second
of this process (less sensitive to other processes on the cores).
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from labelgen.train import PairDataset
from labelgen.train.data.loader import keep_freed_memory
from labelgen.train.data.source import InMemoryDataset


class OnTheFlySource(InMemoryDataset):
    """The open_dataset interface over raw inputs: each access loads the files and computes the labels
    (windows are cut from the full result, as on-the-fly loaders do)."""

    def __init__(self, records, pairs, root):
        from labelgen.taxonomy import default_taxonomy

        super().__init__([], pairs)
        self.records = {r.name: r for r in records}
        self.names = list(self.records)
        self.root, self.taxonomy = Path(root), default_taxonomy()

    def _sample(self, key):
        from labelgen.io.sample import load_sample
        from labelgen.labels import compute_labels

        record = self.records[key if isinstance(key, str) else self.names[key]]
        raw = load_sample(record, self.root, taxonomy=self.taxonomy)
        labels = compute_labels(raw.depth, raw.K, classes=raw.classes, normals=raw.normals)
        return {"name": raw.name, "image": raw.image, "depth": raw.depth, "K": raw.K, "pose": raw.pose, **labels}

    def shape_of(self, key):
        from labelgen.io.images import image_size

        record = self.records[key if isinstance(key, str) else self.names[key]]
        return image_size(self.root / record.image)

    def read_geometry(self, key, stride=1):
        from labelgen.io.depth import read_depth, sanitize_depth
        from labelgen.ops.camera import Camera
        from labelgen.shards.coarse import coarse_grid

        record = self.records[key if isinstance(key, str) else self.names[key]]
        path = self.root / record.depth
        depth = sanitize_depth(read_depth(path, record.depth_format), path=path)
        return {"name": record.name, "depth": coarse_grid(depth, stride),
                "K": Camera(record.K, depth.shape[:2]).subsampled(stride).K, "pose": None if record.pose is None else np.asarray(record.pose)}


def index_raw(root, scene_info: str, trust_pickle: bool):
    from labelgen.io.megadepth import index_megadepth

    result = index_megadepth(root, scene_info=scene_info, trust_pickle=trust_pickle)
    return result.records, result.pairs


def write_shards(out, raw_root, scene_info: str):
    """Shards as `labelgen run` makes them (default stored grid: long side 1024)."""
    from labelgen.engine.run import run
    from labelgen.engine.run_recipe import load_run_config

    run(load_run_config(None, ["input.kind=megadepth", f"input.root={raw_root}", f"input.scene_info={scene_info}",
                               "input.trust_pickle=true", "keypoints.num_homographies=4", "engine.scheduler=threads",
                               "engine.workers=1"]), out, progress=False)


def time_pairs(dataset, count: int) -> tuple[float, float]:
    """(pairs per wall second, pairs per CPU second of this process) over `count` items (cycling through the
    dataset), after one warm-up item."""
    dataset[0]
    wall, cpu = time.perf_counter(), time.process_time()
    for k in range(count):
        dataset[k % len(dataset)]
    return count / (time.perf_counter() - wall), count / (time.process_time() - cpu)


def spread(rates: list[float]) -> str:
    return f"{statistics.median(rates):7.1f} ({min(rates):.1f}-{max(rates):.1f})"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, help="labelgen output folder (shards)")
    parser.add_argument("--raw", type=Path, help="raw MegaDepth root the shards were made from")
    parser.add_argument("--demo", action="store_true", help="build a synthetic tree and its shards first")
    parser.add_argument("--scene-info", default="scene_info_0.1_0.7", help="scene_info folder under --raw")
    parser.add_argument("--trust-pickle", action="store_true", help="allow loading pickled scene_info npz")
    parser.add_argument("--size", type=int, nargs=2, default=(1200, 1600), metavar=("H", "W"),
                        help="demo image size (MegaDepth's is about 1200 x 1600)")
    parser.add_argument("--pairs", type=int, default=60, help="items timed per loader")
    parser.add_argument("--crop", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=3, help="timings per loader, interleaved")
    parser.add_argument("--keep", type=Path, help="with --demo: build the tree and shards here and keep them")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    keep_freed_memory()  # as make_loader's workers do (seed_worker)
    with tempfile.TemporaryDirectory() as tmp:
        if args.demo:
            tmp = args.keep or tmp
            from labelgen.demo.dataset import make_demo_dataset

            args.raw, args.data = Path(tmp) / "raw", Path(tmp) / "out"
            make_demo_dataset(args.raw, n_scenes=1, n_images=6, size=tuple(args.size))
            write_shards(args.data, args.raw, args.scene_info)
        elif args.data is None or args.raw is None:
            parser.error("give --demo, or both --data and --raw")
        raw = OnTheFlySource(*index_raw(args.raw, args.scene_info, args.demo or args.trust_pickle), args.raw)
        options = {"crop": (args.crop, args.crop), "overlap": (0.0, 1.0)}
        shards = PairDataset(args.data, **options)
        shared = {(i, j) for i, j, _ in shards.pairs} & {(i, j) for i, j, _ in raw.pairs}
        raw.pairs = [p for p in raw.pairs if (p[0], p[1]) in shared]
        shards.pairs = [p for p in shards.pairs if (p[0], p[1]) in shared]
        on_the_fly = PairDataset(raw, **options)
        timings = [(time_pairs(shards, args.pairs), time_pairs(on_the_fly, args.pairs)) for _ in range(args.repeats)]
        valid = np.mean([shards[k]["corr"]["valid"].float().mean().item() for k in range(min(5, len(shards)))])
    print(f"pairs: {len(shared)}  crop: {args.crop}x{args.crop}  timed items: {args.pairs} x {args.repeats}  "
          f"valid corr: {valid:.2f}")
    print(f"{'pairs/s per worker':19} {'wall: median (range)':>22} {'per CPU second':>22}")
    for k, label in enumerate(("shards", "on the fly")):
        print(f"{label:19} {spread([t[k][0] for t in timings]):>22} {spread([t[k][1] for t in timings]):>22}")
    print(f"{'speed-up':19} {spread([t[0][0] / t[1][0] for t in timings]):>22} "
          f"{spread([t[0][1] / t[1][1] for t in timings]):>22}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
