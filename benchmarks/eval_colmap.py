"""`labelgen eval reconstruction` and `eval localization --leave-one-out` (SIFT and ORB, cold feature cache) next
to pycolmap's own SIFT pipeline (extract_features + match_exhaustive + incremental_mapping) on the same images:
labelgen.testing.eval_scenes.make_colmap_scene's posed views of the folded surface. Prints each run's figures
(registered images, points, mean track length, reprojection error, rotation error against the true poses after a
similarity alignment; the three accuracy shares) and its wall time, also as a ratio to pycolmap's pipeline.

  python benchmarks/eval_colmap.py [--views 8] [--size 240x320] [--radius 0.3] [--max-keypoints 2048] [--repeat 1]
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
import time
from pathlib import Path

import pycolmap

from labelgen.cli import main
from labelgen.eval.colmap_models import aligned_pose_errors, scene_scale
from labelgen.eval.reconstruction import ALIGN_SHARE
from labelgen.testing.eval_scenes import make_colmap_scene


def labelgen_eval(args: list[str], out: Path) -> tuple[tuple[float, float], dict]:
    start, cpu = time.perf_counter(), time.process_time()
    with contextlib.redirect_stdout(io.StringIO()):
        code = main([*args, "--out", str(out), "--no-progress"])
    seconds = time.perf_counter() - start, time.process_time() - cpu
    if code != 0:
        raise SystemExit(f"labelgen {' '.join(args)} exited {code}")
    return seconds, json.loads((out / "results.json").read_text())


def pycolmap_sift(scene, work: Path, max_keypoints: int) -> tuple[tuple[float, float], dict]:
    """pycolmap's SIFT pipeline with the true (shared PINHOLE) camera fixed, as labelgen's --reference run has."""
    database = work / "database.db"
    start, cpu = time.perf_counter(), time.process_time()
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    camera = pycolmap.Reconstruction(str(scene.sparse)).camera(1)
    reader.camera_params = ",".join(f"{v:.10g}" for v in camera.params)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.sift.max_num_features = max_keypoints
    pycolmap.extract_features(database, scene.images, camera_mode=pycolmap.CameraMode.SINGLE,
                              reader_options=reader, extraction_options=extraction, device=pycolmap.Device.cpu)
    pycolmap.match_exhaustive(database, device=pycolmap.Device.cpu)
    options = pycolmap.IncrementalPipelineOptions()
    options.ba_refine_focal_length = options.ba_refine_extra_params = options.ba_refine_principal_point = False
    (work / "sparse").mkdir()
    models = pycolmap.incremental_mapping(database, scene.images, work / "sparse", options)
    seconds = time.perf_counter() - start, time.process_time() - cpu
    model = max(models.values(), key=lambda m: m.num_reg_images())
    reference = pycolmap.Reconstruction(str(scene.sparse))
    errors = aligned_pose_errors(model, reference, ALIGN_SHARE * scene_scale(reference)) or {}
    return seconds, {"registered": model.num_reg_images(), "points": model.num_points3D(),
                     "mean_track_length": model.compute_mean_track_length(),
                     "mean_reprojection_error_px": model.compute_mean_reprojection_error(),
                     "max_rotation_error_deg": max((e.rotation_deg for e in errors.values()), default=None)}


def _fmt(value) -> str:
    return "-" if value is None else f"{value:.2f}" if isinstance(value, float) else str(value)


def main_(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=8)
    parser.add_argument("--size", default="240x320", help="HxW of the views")
    parser.add_argument("--radius", type=float, default=0.3, help="camera ring radius, x the scene depth")
    parser.add_argument("--max-keypoints", type=int, default=2048)
    parser.add_argument("--repeat", type=int, default=1, help="runs of each, the fastest reported")
    args = parser.parse_args(argv)
    h, w = (int(v) for v in args.size.split("x"))
    pycolmap.logging.minloglevel = 2
    with tempfile.TemporaryDirectory() as tmp:
        scene = make_colmap_scene(Path(tmp) / "scene", n_views=args.views, hw=(h, w), radius=args.radius)
        common = ["--images", str(scene.images), "--reference", str(scene.sparse),
                  "--max-keypoints", str(args.max_keypoints)]
        runs = {}
        for k in range(args.repeat):
            timings = {}
            timings["pycolmap sift pipeline"] = pycolmap_sift(scene, Path(tempfile.mkdtemp(dir=tmp)),
                                                              args.max_keypoints)
            for extractor in ("sift", "orb"):
                timings[f"reconstruction {extractor}"] = labelgen_eval(
                    ["eval", "reconstruction", *common, "--extractor", extractor], Path(tmp) / f"r{extractor}{k}")
                timings[f"localization loo {extractor}"] = labelgen_eval(
                    ["eval", "localization", *common, "--leave-one-out", "--extractor", extractor],
                    Path(tmp) / f"l{extractor}{k}")
            for name, (seconds, result) in timings.items():
                if name not in runs or seconds[0] < runs[name][0][0]:
                    runs[name] = (seconds, result)
    base = runs["pycolmap sift pipeline"][0]
    print(f"{args.views} views {h}x{w}, ring radius {args.radius} x depth, max {args.max_keypoints} keypoints, "
          f"fastest of {args.repeat} (wall s, process CPU s, each as a ratio to pycolmap's pipeline)")
    print(f"{'run':28s} {'wall':>6s} {'x':>5s} {'cpu':>6s} {'x':>5s}  figures")
    for name, (seconds, result) in runs.items():
        if name.startswith("localization"):
            figures = " ".join(f"{key}={_fmt(value)}" for key, value in result["shares"]["all"].items())
            figures += f" median_m={_fmt(result['median_position_error'])}"
        else:
            keys = ("registered", "points", "mean_track_length", "mean_reprojection_error_px",
                    "max_rotation_error_deg")
            figures = " ".join(f"{key}={_fmt(result[key])}" for key in keys)
        (wall, cpu) = seconds
        print(f"{name:28s} {wall:6.2f} {wall / base[0]:5.2f} {cpu:6.2f} {cpu / base[1]:5.2f}  {figures}")


if __name__ == "__main__":
    main_()
