"""Keypoint stage (homographic adaptation) on one native 1600x1200 textured image, one thread.

Run: python benchmarks/keypoints.py [--homographies 16] [--repeats 3] [--baseline REV] [--no-torch] [--size 1600]
(--size: the long side, 4:3; 1024 is the shipped recipes' stored grid). Prints ms/image, wall and CPU (process time = worker time), for
  - the CPU path (labelgen.ops.keypoints.detect_keypoints), on an image of a size seen before (its homographies
    and coverage cached) and of a new size (native MegaDepth sizes mostly differ: 1600x1063, 1600x1066, ...),
  - the torch path on the CPU (labelgen.ops.keypoints_torch; on a GPU it is benchmarks/gpu_stages.py),
  - with --baseline REV: labelgen/ops/keypoints.py (and keypoint_kernels.py where REV has it) as of git revision
    REV (e.g. 07a6db1, the OpenCV-only path before the fused kernels), loaded from git for comparison only, timed
    in turns with the CPU path (from a revision where keypoints.py was split into keypoint_config, _responses
    and _warps, only its aggregation and NMS: its imports of those resolve to this tree's),
and how many of the CPU path's keypoints each other path finds within 1 px (both ways).
The image is a demo view (labelgen.demo, rendered boxes with cell texture) written as JPEG and read back.
"""
from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from labelgen.demo.dataset import make_demo_dataset
from labelgen.ops import keypoint_warps
from labelgen.ops.keypoints import KeypointConfig, detect_keypoints
from labelgen.ops.keypoints_torch import detect_keypoints_batch

REPO = Path(__file__).resolve().parents[1]


def demo_image(size=(1200, 1600)) -> np.ndarray:
    """RGB uint8 (H, W, 3): the first demo view at the given size."""
    with tempfile.TemporaryDirectory() as tmp:
        dataset = make_demo_dataset(tmp, n_scenes=1, n_images=2, size=size)
        return cv2.imread(str(Path(tmp) / dataset.images[0].image))[:, :, ::-1].copy()


def baseline_module(revision: str, folder: Path):
    """labelgen/ops/keypoints.py at a git revision, written to ``folder`` and imported as a sibling of
    labelgen.ops.keypoints (its relative imports resolve against labelgen.ops), with that revision's
    keypoint_kernels.py where it has one."""
    def source(name: str) -> str | None:
        shown = subprocess.run(["git", "show", f"{revision}:labelgen/ops/{name}.py"], cwd=REPO, check=False,
                               capture_output=True, text=True)
        return shown.stdout if shown.returncode == 0 else None

    def load(name: str, text: str):
        path = folder / f"{name}_baseline.py"
        path.write_text(text)
        spec = importlib.util.spec_from_file_location(f"labelgen.ops.{name}_baseline", path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # dataclasses look their module up while it runs
        spec.loader.exec_module(module)
        return module

    text = source("keypoints")
    if text is None:
        raise SystemExit(f"{revision} has no labelgen/ops/keypoints.py")
    kernels = source("keypoint_kernels")
    if kernels is not None:
        load("keypoint_kernels", kernels)
        text = text.replace("from . import keypoint_kernels as kernels",
                            "from . import keypoint_kernels_baseline as kernels")
    return load("keypoints", text)


def timed(fns: dict, repeats: int) -> dict:
    """name -> (wall ms, CPU ms, last result) per call of each function, best of ``repeats`` after one warm-up
    call each; the functions take turns, so load from elsewhere on the machine falls on all of them alike."""
    results = {name: fn() for name, fn in fns.items()}
    walls, cpus = {name: [] for name in fns}, {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            wall, cpu = time.perf_counter(), time.process_time()
            results[name] = fn()
            walls[name].append(time.perf_counter() - wall)
            cpus[name].append(time.process_time() - cpu)
    return {name: (min(walls[name]) * 1e3, min(cpus[name]) * 1e3, results[name]) for name in fns}


def new_size(detect):
    """``detect`` on an image of a size not seen before: the per-size caches emptied first."""
    def call():
        keypoint_warps.adaptation.cache_clear()
        keypoint_warps.coverage_weight.cache_clear()
        return detect()
    return call


def match_rates(a: np.ndarray, b: np.ndarray, tolerance: float = 1.0) -> tuple[float, float]:
    dist = np.linalg.norm(a[:, None] - b[None], axis=-1)
    return float((dist.min(axis=1) <= tolerance).mean()), float((dist.min(axis=0) <= tolerance).mean())


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--homographies", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--baseline", help="git revision whose labelgen/ops/keypoints.py to time as well")
    parser.add_argument("--no-torch", action="store_true", help="skip the torch path on the CPU")
    parser.add_argument("--size", type=int, default=1600, help="long side of the 4:3 image")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    image = demo_image((args.size * 3 // 4, args.size))
    config = KeypointConfig(num_homographies=args.homographies)
    print(f"{image.shape[1]}x{image.shape[0]} demo image, {args.homographies} homographies, 1 thread, "
          f"best of {args.repeats}")
    fns = {"CPU path": lambda: detect_keypoints(image, config),
           "CPU path, new image size": new_size(lambda: detect_keypoints(image, config))}
    if args.baseline:
        with tempfile.TemporaryDirectory() as folder:
            old = baseline_module(args.baseline, Path(folder))
        old_config = old.KeypointConfig(num_homographies=args.homographies)
        fns[f"baseline {args.baseline}"] = lambda: old.detect_keypoints(image, old_config)
        if hasattr(old, "coverage_weight"):
            def old_new_size():
                old.adaptation.cache_clear()
                old.coverage_weight.cache_clear()
                return old.detect_keypoints(image, old_config)
            fns[f"baseline {args.baseline}, new image size"] = old_new_size
    if not args.no_torch:
        fns["torch path on the CPU"] = lambda: detect_keypoints_batch([image], config, "cpu")[0]
    rows = timed(fns, args.repeats)
    wall, cpu, (xy, _) = rows.pop("CPU path")
    print(f"  {'CPU path (fused numba)':40s} {wall:7.1f} ms wall {cpu:7.1f} ms CPU   {len(xy)} keypoints")
    for name, (other_wall, other_cpu, (other_xy, _)) in rows.items():
        to_other, from_other = match_rates(xy, other_xy)
        print(f"  {name:40s} {other_wall:7.1f} ms wall {other_cpu:7.1f} ms CPU   = {other_cpu / cpu:.2f}x the CPU "
              f"path's CPU time; its keypoints within 1 px: {to_other:.3f} / {from_other:.3f} (both ways)")

if __name__ == "__main__":
    main()
