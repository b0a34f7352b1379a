"""`labelgen run` at native size next to the floor and a plain researcher script, same data, same run.

Run: python benchmarks/run_throughput.py [--images 16] [--repeats 2] [--shard-size 64] [--keypoints] [--varied-sizes]
Builds a MegaDepth-layout tree (labelgen.demo: jpg + h5 `depth` + LoFTR-style scene_info with K), half
1600x1194 and half 1242x827 views (--varied-sizes: a scene of two views per size, each scene's a few pixels
shorter than the last of its kind, as undistorted MegaDepth images mostly differ), then times, per repeat:
  - floor: decode jpg + h5 depth and compute the spec labels with OpenCV/numpy in 2 warm processes,
    nothing written (its labels are checked against labelgen's once);
  - plain script: one process, h5py + cv2 reads, scipy filters, np.gradient normals, one compressed npz
    per image;
  - `labelgen run pipelines/megadepth_gt.yaml` as a command, 2 workers, native size, keypoints off
    (unless --keypoints): ms/image over its labelling wall time (report.json, the run's samples/s), and
    apart from it the command's fixed cost (imports, index, start-up, finalize, report).
Prints ms/image, the ratios labelgen/floor and script/labelgen, and the run's worker-time breakdown.
--baseline B also runs checkout B's labelgen on the same data in each repeat (the two take turns going first,
each between two floors) and prints its ratio to the floor beside this checkout's.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import h5py
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from label_ops import naive_labels

from labelgen.demo.dataset import SCENE_INFO_DIR, make_demo_dataset
from labelgen.io.megadepth import index_megadepth
from labelgen.spec import LabelSpec

REPO = Path(__file__).resolve().parent.parent
RECIPE = REPO / "pipelines" / "megadepth_gt.yaml"
SIZES = ((1194, 1600), (827, 1242))  # (H, W) of MegaDepth's two common native sizes
FLOOR_PROCESSES = 2


def varied_sizes(n_scenes: int) -> list[tuple[int, int]]:
    """(H, W) of n_scenes scenes: SIZES in turn, each one a few pixels shorter than the last of its kind."""
    return [(h - 3 * (k // len(SIZES)), w) for k, (h, w) in ((k, SIZES[k % len(SIZES)]) for k in range(n_scenes))]


def build_tree(root: Path, n_images: int, varied: bool = False) -> list[dict]:
    """Half the views at each of SIZES, one scene per size, or (varied) scenes of two views, each scene its
    own size (unless root holds them already); returns [{image, depth, K}] relative to root."""
    if not (root / SCENE_INFO_DIR).is_dir():
        per_size = max(1, n_images // len(SIZES))
        scenes = [(2, size) for size in varied_sizes(max(1, n_images // 2))] if varied else \
            [(per_size, size) for size in SIZES]
        for k, (n, size) in enumerate(scenes):
            make_demo_dataset(root, n_scenes=1, n_images=n, size=size, first_scene=k + 1)
    index = index_megadepth(root, scene_info=SCENE_INFO_DIR, trust_pickle=True)
    return [{"image": r.image, "depth": r.depth, "K": np.asarray(r.K, np.float64)} for r in index.records]


# ---- the floor: the least work the labels need, in plain OpenCV/numpy -------------------------------------

def floor_labels(depth: np.ndarray, K: np.ndarray, spec: LabelSpec) -> dict:
    """LABELSPEC 3-4 with OpenCV/numpy in float32. depth float32 (H, W), 0 = invalid; K (3, 3). Returns
    stability, stability_valid, normal (H, W, 3), normal_valid."""
    f32 = np.float32
    valid = (depth > 0) & (depth < np.inf)
    d = np.where(valid, depth, f32(0))
    p1, p99 = (f32(p) for p in np.percentile(d[valid], [spec.percentile_low, spec.percentile_high]))
    d_n = np.zeros_like(d)
    if p99 - p1 > spec.flat_rel_tol * abs(p99):
        np.clip((d - p1) * (f32(1) / (p99 - p1)), f32(0), f32(1), out=d_n)
        d_n[~valid] = 0
    taps = cv2.getGaussianKernel(2 * spec.gauss_radius + 1, spec.gauss_sigma, cv2.CV_32F)
    border = cv2.BORDER_REFLECT_101
    num = cv2.sepFilter2D(d_n, -1, taps, taps, borderType=border)
    den = cv2.sepFilter2D(valid.astype(f32), -1, taps, taps, borderType=border)
    supported = den >= spec.min_support
    smooth = np.where(supported, num / np.where(supported, den, f32(1)), f32(0))
    delta = cv2.magnitude(cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3, borderType=border),
                          cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3, borderType=border))
    lap = cv2.Laplacian(smooth, cv2.CV_32F, ksize=1, borderType=border)
    response = cv2.scaleAdd(cv2.absdiff(lap, 0), spec.alpha_l / spec.alpha_d, delta) * f32(-spec.gamma * spec.alpha_d)
    stability = cv2.exp(response) * f32(1 - spec.eps) + f32(spec.eps)
    stability_valid = cv2.erode(valid.view(np.uint8), np.ones((3, 3), np.uint8), borderType=border).view(bool)

    # n ~ Pv x Pu in closed form on the interior (see labelgen/ops/normals.py); it already faces the camera
    H, W = d.shape
    fx, fy, cx, cy = (f32(v) for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
    right, left, down, up = d[1:-1, 2:], d[1:-1, :-2], d[2:, 1:-1], d[:-2, 1:-1]
    su, sv = right + left, down + up
    nx = (right - left) * sv * fx
    ny = (down - up) * su * fy
    xn = (np.arange(1, W - 1, dtype=f32) - cx) / fx
    yn = ((np.arange(1, H - 1, dtype=f32) - cy) / fy)[:, None]
    nz = su * sv
    nz += nx * xn
    nz += ny * yn
    np.negative(nz, out=nz)
    normal_valid = np.zeros((H, W), bool)
    inner = normal_valid[1:-1, 1:-1]
    np.logical_and.reduce([valid[1:-1, 1:-1], valid[1:-1, 2:], valid[1:-1, :-2], valid[2:, 1:-1], valid[:-2, 1:-1]],
                          out=inner)
    scale = cv2.sqrt(nx * nx + ny * ny + nz * nz)
    np.divide(f32(1), scale, out=scale, where=inner)
    scale[~inner] = 0
    normal = np.zeros((H, W, 3), f32)
    for axis, component in enumerate((nx, ny, nz)):
        np.multiply(component, scale, out=normal[1:-1, 1:-1, axis])
    return {"stability": stability, "stability_valid": stability_valid, "normal": normal,
            "normal_valid": normal_valid}


def read_inputs(root: Path, item: dict):
    """(image BGR uint8, depth float32) decoded from the jpg bytes and the h5 `depth` dataset."""
    image = cv2.imdecode(np.frombuffer((root / item["image"]).read_bytes(), np.uint8), cv2.IMREAD_COLOR)
    with h5py.File(root / item["depth"], "r") as src:
        depth = src["depth"][()].astype(np.float32)
    return image, depth


def _floor_init():
    cv2.setNumThreads(1)


def _floor_one(job) -> int:
    root, item = job
    image, depth = read_inputs(Path(root), item)
    labels = floor_labels(depth, item["K"], LabelSpec())
    return image.shape[0] + int(labels["stability_valid"].any())


def floor_ms(pool, root: Path, items: list[dict]) -> float:
    start = time.perf_counter()
    pool.map(_floor_one, [(str(root), item) for item in items], chunksize=1)
    return (time.perf_counter() - start) / len(items) * 1e3


def check_floor(root: Path, item: dict) -> str:
    """How far the floor's labels are from labelgen's on one image (the floor must do the same work)."""
    from labelgen.labels import compute_labels

    _, depth = read_inputs(root, item)
    ours, theirs = floor_labels(depth, item["K"], LabelSpec()), compute_labels(depth, item["K"])
    both = ours["stability_valid"] & theirs["stability_valid"]
    cos = (ours["normal"] * theirs["normal"]).sum(-1)[theirs["normal_valid"]]
    masks_equal = bool((ours["normal_valid"] == theirs["normal_valid"]).all()
                       and (ours["stability_valid"] == theirs["stability_valid"]).all())
    return (f"floor vs labelgen labels: stability max |diff| "
            f"{np.abs(ours['stability'] - theirs['stability'])[both].max():.1e}, normal max angle "
            f"{np.degrees(np.arccos(np.clip(cos.min(), -1, 1))):.2e} deg, masks equal: {masks_equal}")


# ---- the plain researcher script ----------------------------------------------------------------------------

def plain_script_ms(root: Path, items: list[dict], out: Path) -> float:
    """One process: cv2 + h5py reads, scipy / np.gradient labels, one compressed npz per image."""
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    for k, item in enumerate(items):
        image = cv2.imread(str(root / item["image"]))
        with h5py.File(root / item["depth"], "r") as src:
            depth = src["depth"][...]
        classes = np.full(depth.shape, 255, np.uint8)
        s, s_valid, n, v = naive_labels(depth, item["K"], classes)
        np.savez_compressed(out / f"{k:05d}.npz", image=image, depth=depth, stability=s.astype(np.float32),
                            stability_valid=s_valid, normal=n.astype(np.float32), sn_vector=v.astype(np.float32))
    elapsed = time.perf_counter() - start
    shutil.rmtree(out)
    return elapsed / len(items) * 1e3


# ---- labelgen run, the command a user types ----------------------------------------------------------------

def labelgen_run(root: Path, out: Path, args, repo: Path = REPO) -> dict:
    """Run the recipe of `repo` (default this checkout) as a subprocess, with that checkout's labelgen; return
    its report plus the command's own wall time."""
    recipe = repo / RECIPE.relative_to(REPO)
    command = [sys.executable, "-m", "labelgen.cli", "run", str(recipe), "--root", str(root), "--out", str(out),
               "--workers", "2", "--no-progress", "--overwrite",
               "--set", f"input.scene_info={SCENE_INFO_DIR}", "--set", "input.trust_pickle=true",
               "--set", "output.long_side=null", "--set", f"keypoints.enabled={str(args.keypoints).lower()}"]
    if args.shard_size:
        command += ["--shard-size", str(args.shard_size)]
    env = {**os.environ, "PYTHONPATH": f"{repo}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    start = time.perf_counter()
    first_line = None
    # cwd: `python -m` puts the working directory first on sys.path, ahead of PYTHONPATH
    with subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                          cwd=repo) as proc:
        lines = []
        for line in proc.stdout:
            if first_line is None:
                first_line = (time.perf_counter() - start, line.rstrip())
            lines.append(line)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"labelgen run failed ({proc.returncode}):\n{''.join(lines)}")
    report = json.loads((out / "report.json").read_text())
    shutil.rmtree(out)
    finalize = re.search(r"finalize ([0-9.]+) s", lines[-1])  # absent from older versions' summaries
    return {**report, "command_s": wall, "first_line": first_line, "finalize_s": float(finalize[1]) if finalize else None}


def report_repeat(repeat: int, n: int, floor: float, script: float | None, run: dict) -> dict:
    """Print one repeat's line; return its numbers."""
    timings = run["timings"]
    labelling_s = timings["labelling_s"]
    ours = labelling_s / n * 1e3
    stage = " ".join(f"{k[:-2]} {timings[k] / n * 1e3:.0f}" for k in ("load_s", "label_s", "write_s"))
    print(f"repeat {repeat + 1}: floor {floor:.0f} ms/image | labelgen {ours:.0f} ms/image "
          f"({ours / floor:.2f}x the floor; worker ms/image: {stage}; {run['samples_per_s']:.2f} samples/s) | "
          + ("script skipped" if script is None else f"script {script:.0f} ms/image ({script / ours:.1f}x labelgen)"))
    print(f"  command {run['command_s']:.2f} s = labelling {labelling_s:.2f} s + fixed "
          f"{run['command_s'] - labelling_s:.2f} s (workers ready {timings['start_up_s']:.2f} s after the run's start,"
          f" index {timings['index_s']:.2f} s; finalize + shutdown {run['finalize_s']:.2f} s); first line after "
          f"{run['first_line'][0]:.2f} s: {run['first_line'][1]!r}")
    return {"floor_ms": floor, "script_ms": script, "labelgen_ms": ours, "command_s": run["command_s"],
            "fixed_s": run["command_s"] - labelling_s, "first_line_s": run["first_line"][0]}


def summarise(rows: list[dict]) -> None:
    def spread(values, digits):
        return f"median {np.median(values):.{digits}f}, range {min(values):.{digits}f}-{max(values):.{digits}f}"

    print(f"labelgen / floor: {spread([r['labelgen_ms'] / r['floor_ms'] for r in rows], 2)} over {len(rows)} repeats")
    if rows[0]["script_ms"] is not None:
        print(f"script / labelgen: {spread([r['script_ms'] / r['labelgen_ms'] for r in rows], 1)}")
    print(f"fixed cost of the command (s): {spread([r['fixed_s'] for r in rows], 2)}; first line (s): "
          f"{spread([r['first_line_s'] for r in rows], 2)}")
    if "baseline_command_s" in rows[0]:
        print(f"baseline / floor: {spread([r['baseline_ms'] / r['baseline_floor_ms'] for r in rows], 2)}; "
              f"labelling ms/image, baseline / this checkout: "
              f"{spread([r['baseline_ms'] / r['labelgen_ms'] for r in rows], 2)}")
        print(f"whole command, baseline / this checkout: "
              f"{spread([r['baseline_command_s'] / r['command_s'] for r in rows], 2)}")
        print(f"baseline's fixed cost (s): {spread([r['baseline_fixed_s'] for r in rows], 2)}; first line (s): "
              f"{spread([r['baseline_first_line_s'] for r in rows], 2)}")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--images", type=int, default=16, help="views in all, half per native size")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--shard-size", type=int, default=None, help="default: the recipe's")
    parser.add_argument("--keypoints", action="store_true", help="keypoint stage on (off by default)")
    parser.add_argument("--no-script", action="store_true", help="skip the (slow) plain script")
    parser.add_argument("--varied-sizes", action="store_true", help="each scene of two views its own size "
                        "(use another --data folder than for the two-size tree)")
    parser.add_argument("--data", type=Path, help="keep the generated tree here and reuse it next time")
    parser.add_argument("--baseline", type=Path, help="another labelgen checkout (e.g. `git worktree add B REV`): "
                        "its command is timed on the same data right after each run, whole-command wall time")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="labelgen-bench-"))
    try:
        root = args.data or work / "data"
        t0 = time.perf_counter()
        items = build_tree(root, args.images, args.varied_sizes)
        n = len(items)
        sizes = sorted({cv2.imread(str(root / item["image"])).shape[:2] for item in items}, reverse=True)
        print(f"{n} MegaDepth-layout views ({len(sizes)} sizes: {', '.join(f'{w}x{h}' for h, w in sizes[:4])}"
              f"{', ...' if len(sizes) > 4 else ''}) built in {time.perf_counter() - t0:.0f} s")
        print(check_floor(root, items[0]))
        rows = []
        context = multiprocessing.get_context("spawn")
        with context.Pool(FLOOR_PROCESSES, initializer=_floor_init) as pool:
            pool.map(_floor_one, [(str(root), items[-1])] * FLOOR_PROCESSES)  # imports and caches warm
            for repeat in range(args.repeats):
                # each run between two floors (the machine's load drifts); with a baseline, the two trees take
                # turns going first, so neither always runs on the warmer or the busier side
                floors = [floor_ms(pool, root, items)]
                trees = [REPO, args.baseline.resolve()] if args.baseline else [REPO]
                runs = [None] * len(trees)
                for k in range(len(trees)) if repeat % 2 == 0 else reversed(range(len(trees))):
                    runs[k] = labelgen_run(root, work / "out", args, repo=trees[k])
                    floors.append(floor_ms(pool, root, items))
                    runs[k]["floor_ms"] = (floors[-2] + floors[-1]) / 2
                run = runs[0]
                script = None if args.no_script else plain_script_ms(root, items, work / "script")
                rows.append(report_repeat(repeat, n, run["floor_ms"], script, run))
                if args.baseline:
                    baseline = runs[1]
                    fixed = baseline["command_s"] - baseline["timings"]["labelling_s"]
                    ms = baseline["timings"]["labelling_s"] / n * 1e3
                    rows[-1].update(baseline_command_s=baseline["command_s"], baseline_fixed_s=fixed,
                                    baseline_first_line_s=baseline["first_line"][0], baseline_ms=ms,
                                    baseline_floor_ms=baseline["floor_ms"])
                    print(f"  baseline {args.baseline}: {ms:.0f} ms/image ({ms / baseline['floor_ms']:.2f}x its floor "
                          f"{baseline['floor_ms']:.0f}; {ms / rows[-1]['labelgen_ms']:.2f}x this checkout's), command "
                          f"{baseline['command_s']:.2f} s ({baseline['command_s'] / run['command_s']:.2f}x) = labelling "
                          f"{baseline['timings']['labelling_s']:.2f} s + fixed {fixed:.2f} s; first line after "
                          f"{baseline['first_line'][0]:.2f} s")
        summarise(rows)
        print(json.dumps(rows))
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
