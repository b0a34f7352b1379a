"""`labelgen eval pose` (MegaDepth-1500 relative pose) and `labelgen eval homography` (HPatches)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import ConfigError
from .extractor_specs import SPEC_HELP

POSE_HELP = """\
Relative pose AUC@5/10/20 (percent) over the pairs of a manifest made by `labelgen index megadepth` (K and
world-to-camera pose per image), as LoFTR and LightGlue evaluate MegaDepth-1500: mutual nearest neighbours,
cv2.findEssentialMat RANSAC (threshold --ransac-px over the mean focal length, confidence 0.99999),
recoverPose; error = max(rotation, translation direction angle); a pair without an estimate counts as an
infinite error. Writes OUT/results.json, OUT/pairs.csv, OUT/pose_error.png; features are cached in OUT/cache/
(reruns resume)."""

HOMOGRAPHY_HELP = """\
HPatches (hpatches-sequences-release: i_*/ and v_*/ with 1.ppm..6.ppm and H_1_2..H_1_6; D2-Net's 8 excluded
sequences skipped): MMA at 1..10 px of mutual-NN matches, reprojecting image 1's keypoints through H_1_k, and
homography AUC of the mean corner error after cv2.findHomography RANSAC; illumination (i), viewpoint (v)
and all.
Writes OUT/results.json and OUT/mma.png; features are cached in OUT/cache/ (reruns resume)."""


def _thresholds(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not values or min(values) <= 0:
        raise argparse.ArgumentTypeError("thresholds must be positive")
    return values


def _common(parser) -> None:
    parser.add_argument("--extractor", required=True, nargs="+", action="extend", metavar="SPEC",
                        help=f"{SPEC_HELP}; several give one table (repeatable)")
    parser.add_argument("--max-keypoints", type=int, default=2048, help="keypoints per image (default 2048)")
    parser.add_argument("--nms", type=int, default=4,
                        help="GESS non-maximum suppression radius, px (default 4)")
    parser.add_argument("--device", default="auto", help="GESS inference device: auto, cpu or cuda[:N]")
    parser.add_argument("--batch-size", type=int, default=8, help="same-size images per GESS forward pass")
    parser.add_argument("--out", required=True, type=Path,
                        help="output folder (results, plots, feature cache)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def register(subparsers) -> None:
    evaluate = subparsers.add_parser("eval", help="evaluate local features: relative pose, HPatches",
                                     description="Evaluate GESS checkpoints, OpenCV baselines or precomputed "
                                                 "features with the paper's protocols.")
    kinds = evaluate.add_subparsers(dest="eval_kind", required=True)
    pose = kinds.add_parser("pose", help="relative pose AUC (MegaDepth-1500 protocol)", description=POSE_HELP,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    pose.add_argument("--manifest", required=True, type=Path, help="manifest from `labelgen index megadepth`")
    pose.add_argument("--root", required=True, type=Path,
                      help="data root the manifest's paths are relative to")
    pose.add_argument("--pairs", type=Path,
                      help="pairs JSON lines {i, j, overlap} (default: MANIFEST.pairs.jsonl)")
    pose.add_argument("--resize", type=int, metavar="LONG_SIDE",
                      help="scale images (and K) down to this long side (default: stored size)")
    pose.add_argument("--ransac-px", type=float, default=0.5, help="RANSAC threshold in pixels (default 0.5)")
    _common(pose)
    pose.set_defaults(func=run_pose)

    homography = kinds.add_parser("homography", help="HPatches MMA and homography AUC",
                                  description=HOMOGRAPHY_HELP,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    homography.add_argument("--root", required=True, type=Path, help="the hpatches-sequences-release folder")
    homography.add_argument("--ransac-px", type=float, default=3.0,
                            help="findHomography threshold, px (default 3)")
    homography.add_argument("--auc-px", type=_thresholds, default=(1.0, 3.0, 5.0),
                            help="corner-error AUC thresholds, px (default 1,3,5; the paper's table: 2,5)")
    _common(homography)
    homography.set_defaults(func=run_homography)


def _extractors(args, long_side: int | None) -> list:
    """Every --extractor built before any work starts, so a missing checkpoint fails at once."""
    from .extractors import build_extractor

    if args.max_keypoints < 1 or args.batch_size < 1 or args.nms < 0:
        raise ConfigError("--max-keypoints and --batch-size must be >= 1, --nms >= 0")
    if long_side is not None and long_side < 8:
        raise ConfigError(f"labelgen eval pose --resize {long_side}: the long side must be >= 8 px")
    if args.ransac_px <= 0:
        raise ConfigError("--ransac-px must be positive")
    specs = list(dict.fromkeys(args.extractor))
    return [build_extractor(spec, max_keypoints=args.max_keypoints, long_side=long_side, nms=args.nms,
                            device_name=args.device, batch_size=args.batch_size) for spec in specs]


def _config(args, extractor, **protocol) -> dict:
    from .. import __version__

    return {**protocol, "extractor": extractor.name, "features": extractor.fingerprint(),
            "max_keypoints": args.max_keypoints, "matcher": "mutual_nn", "labelgen": __version__}


def _finish(table: list[dict], columns, written: list[Path], rows: list[dict]) -> int:
    """Print the table and what was written; exit 1 when not a single pair (of the per-pair rows, each with
    its "failure" record or None) could be evaluated, printing the first failure."""
    from ..errors import record_line
    from .results import format_table

    print(format_table(table, columns))
    print("wrote " + ", ".join(str(path) for path in written))
    if any(row["failure"] is None for row in rows):
        return 0
    why = f"the first failure: {record_line(rows[0]['failure'])}" if rows else "there were no pairs"
    print(f"labelgen eval: no pair could be evaluated; {why}; every failure is in {written[0]}", file=sys.stderr)
    return 1


def run_pose(args) -> int:
    from ..io.manifest import pairs_path
    from .features import FeatureSource
    from .plots import pose_curve_png
    from .pose import AUC_THRESHOLDS, RANSAC_CONFIDENCE, evaluate_pose, load_pose_pairs
    from .results import POSE_COLUMNS, combined, pose_table, write_json, write_pairs_csv

    extractors = _extractors(args, args.resize)
    pairs = load_pose_pairs(args.manifest, args.root, args.pairs)
    items = [item for pair in pairs if pair.failure is None for item in (pair.item0, pair.item1)]
    args.out.mkdir(parents=True, exist_ok=True)
    results = {}
    for extractor in extractors:
        source = FeatureSource(extractor, items, args.out / "cache", progress=not args.no_progress)
        result = evaluate_pose(pairs, source, ransac_px=args.ransac_px, progress=not args.no_progress)
        results[extractor.name] = {**result, "config": _config(
            args, extractor, protocol="relative_pose", manifest=str(args.manifest), root=str(args.root),
            pairs_file=str(args.pairs or pairs_path(args.manifest)), resize=args.resize,
            ransac_px=args.ransac_px, ransac_confidence=RANSAC_CONFIDENCE,
            auc_thresholds_deg=list(AUC_THRESHOLDS), images_extracted=source.extracted)}
    table = pose_table(results)
    written = [args.out / "results.json", args.out / "pairs.csv", args.out / "pose_error.png"]
    write_json(written[0], combined(results, table))
    write_pairs_csv(written[1], results)
    errors = {name: [row["error_deg"] for row in result["per_pair"]] for name, result in results.items()}
    pose_curve_png(written[2], errors)
    rows = [row for result in results.values() for row in result["per_pair"]]
    return _finish(table, POSE_COLUMNS, written, rows)


def run_homography(args) -> int:
    from .features import FeatureSource
    from .homography import EXCLUDED_SEQUENCES, MMA_THRESHOLDS, evaluate_homography, load_homography_pairs
    from .plots import mma_png
    from .results import combined, homography_columns, homography_table, write_json

    extractors = _extractors(args, None)
    pairs = load_homography_pairs(args.root)
    items = [item for pair in pairs for item in (pair.item1, pair.item_k)]
    args.out.mkdir(parents=True, exist_ok=True)
    results = {}
    for extractor in extractors:
        source = FeatureSource(extractor, items, args.out / "cache", progress=not args.no_progress)
        result = evaluate_homography(pairs, source, ransac_px=args.ransac_px, auc_px=args.auc_px,
                                     progress=not args.no_progress)
        results[extractor.name] = {**result, "config": _config(
            args, extractor, protocol="hpatches", root=str(args.root), excluded=list(EXCLUDED_SEQUENCES),
            mma_thresholds_px=list(MMA_THRESHOLDS), auc_thresholds_px=list(args.auc_px),
            ransac_px=args.ransac_px, images_extracted=source.extracted)}
    table = homography_table(results, args.auc_px)
    written = [args.out / "results.json", args.out / "mma.png"]
    write_json(written[0], combined(results, table))
    mma_png(written[1], results)
    rows = [row for result in results.values() for sequence in result["per_sequence"] for row in sequence["pairs"]]
    return _finish(table, homography_columns(args.auc_px), written, rows)
