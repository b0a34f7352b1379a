"""How `labelgen run`'s own costs grow with the number of samples: N tiny samples (manifest rows over a few
small demo files, keypoints off, native size), for N = 1k, 10k, 50k by default. Prints per N the index, plan,
labelling and finalize seconds, the main process's peak RSS and the sizes of index.json and report.json, and
each figure's ratio to the smallest N's per sample (1.0 = linear).

    python benchmarks/scale.py [--sizes 1000,10000,50000] [--workers 2] [--keep DIR]
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RECIPE = "input: {kind: manifest, normals: given}\noutput: {long_side: null, shard_size: 512}\n" \
         "keypoints: {enabled: false}\nengine: {scheduler: processes}\n"


def make_tree(root: Path) -> list[dict]:
    """A 1-scene x 4-view demo tree of 48 x 64 images; its manifest lines."""
    from labelgen.demo.dataset import SCENE_INFO_DIR, make_demo_dataset
    from labelgen.io.megadepth import index_megadepth

    make_demo_dataset(root, n_scenes=1, n_images=4, size=(48, 64))
    result = index_megadepth(root, scene_info=SCENE_INFO_DIR, trust_pickle=True, moge="moge",
                             segmentation="segmentation")
    return [record.to_json() for record in result.records]


def write_manifest(path: Path, lines: list[dict], n: int) -> None:
    with open(path, "w") as handle:
        handle.writelines(json.dumps({**lines[k % len(lines)], "name": f"s{k:07d}"}) + "\n" for k in range(n))


def peak_rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def run_once(root: Path, manifest: Path, out: Path, workers: int) -> dict:
    args = [sys.executable, "-m", "labelgen.cli", "run", str(root / "recipe.yaml"), "--manifest", str(manifest),
            "--root", str(root), "--out", str(out), "--no-progress", "--workers", str(workers)]
    start = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peak = 0.0
    while proc.poll() is None:   # VmHWM only grows: the last reading before exit is the peak
        peak = max(peak, peak_rss_mb(proc.pid) or 0.0)
        time.sleep(0.05)
    stdout, err = proc.communicate()
    if proc.returncode != 0:
        raise SystemExit(f"labelgen run failed ({proc.returncode}): {err}")
    timings = json.loads((out / "report.json").read_text())["timings"]
    return {"index_s": timings["index_s"], "plan_s": timings["plan_s"], "labelling_s": timings["labelling_s"],
            "finalize_s": float(re.search(r"finalize ([0-9.]+) s", stdout).group(1)), "command_s": time.perf_counter() - start, "peak_rss_mb": peak,
            "index_json_kb": (out / "index.json").stat().st_size / 1024,
            "report_json_kb": (out / "report.json").stat().st_size / 1024}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1000,10000,50000")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--keep", help="work in this folder and keep it (default: a temp folder)")
    args = parser.parse_args()
    sizes = [int(n) for n in args.sizes.split(",")]
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(args.keep or scratch)
        root = work / "data"
        lines = make_tree(root)
        (root / "recipe.yaml").write_text(RECIPE)
        rows = []
        for n in sizes:
            manifest = work / f"manifest_{n}.jsonl"
            write_manifest(manifest, lines, n)
            rows.append((n, run_once(root, manifest, work / f"out_{n}", args.workers)))
            print(f"N={n}: " + ", ".join(f"{k} {v:.2f}" for k, v in rows[-1][1].items()), flush=True)
    first_n, first = rows[0]
    keys = list(first)
    print("\nN        " + "  ".join(f"{k:>14}" for k in keys))
    for n, row in rows:
        print(f"{n:<8} " + "  ".join(f"{row[k]:>14.2f}" for k in keys))
    print(f"\nper sample, relative to N={first_n} (1.0 = linear growth)")
    for n, row in rows[1:]:
        print(f"{n:<8} " + "  ".join(f"{(row[k] / n) / max(first[k] / first_n, 1e-12):>14.2f}" for k in keys))


if __name__ == "__main__":
    main()
