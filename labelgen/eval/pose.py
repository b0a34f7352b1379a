"""Relative pose on image pairs with known K and world-to-camera poses (the MegaDepth-1500 protocol of LoFTR
and LightGlue): matches, essential matrix by OpenCV RANSAC (threshold over the mean focal length, then
recoverPose as LoFTR calls it) or PoseLib LO-RANSAC, error = max(rotation error, translation direction error),
AUC@5/10/20."""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, InputError
from ..io.manifest import pairs_path, read_manifest, read_pairs
from .estimators import (
    CHEIRALITY_DISTANCE,
    DEFAULT_POSE_PX,
    MIN_POSE_MATCHES,
    RANSAC_CONFIDENCE,
    opencv_relative_pose,
    poselib_relative_pose,
)
from .feature_layout import detection_camera
from .images import ImageItem
from .metrics import AUC_THRESHOLDS, error_auc, pose_error_deg, relative_pose
from .protocol import Protocol

PAIRS_CSV, CURVE_PNG = "pairs.csv", "pose_error.png"


@dataclass
class PosePair:
    """One pair to evaluate. T_0to1 (4,4) is None when `failure` (an error record) says why it cannot be."""

    name0: str
    name1: str
    item0: ImageItem | None = None
    item1: ImageItem | None = None
    K0: np.ndarray | None = None
    K1: np.ndarray | None = None
    T_0to1: np.ndarray | None = None
    failure: dict | None = None

    @property
    def items(self) -> tuple[ImageItem, ImageItem]:
        return self.item0, self.item1


def load_pose_pairs(manifest: Path, root: Path, pairs_file: Path | None = None) -> list[PosePair]:
    """Pairs of a manifest (from `pairs_file`, else the manifest's FILE.pairs.jsonl) with their images, K and
    relative pose. A pair naming an unknown sample, one without a pose, or one image twice (or two views from one
    place: no baseline) is kept with its failure."""
    root = Path(root)
    if not root.is_dir():
        raise InputError("data root is not a folder", path=root, kind="missing_input",
                         hint="pass the --root the manifest's image paths are relative to")
    records = {record.name: record for record in read_manifest(manifest)}
    pairs_file = Path(pairs_file) if pairs_file is not None else pairs_path(manifest)
    if not pairs_file.is_file():
        raise InputError("no pairs file", path=pairs_file, kind="missing_pairs",
                         hint="pass --pairs P.jsonl, or index with scene_info (then `labelgen index` writes "
                              "the pairs)")
    pairs = []
    for name0, name1, _ in read_pairs(pairs_file):
        pair = PosePair(name0, name1)
        missing = [name for name in (name0, name1) if name not in records]
        unposed = [name for name in (name0, name1) if name in records and records[name].pose is None]
        if missing:
            pair.failure = InputError(f"unknown sample {', '.join(missing)}", path=pairs_file,
                                      kind="unknown_sample", hint="pairs must name samples of the manifest"
                                      ).to_record()
        elif unposed:
            pair.failure = InputError(f"no pose for {', '.join(unposed)}", path=manifest, kind="no_pose",
                                      hint="relative pose needs world-to-camera poses (scene_info, "
                                           "cameras.json)"
                                      ).to_record()
        elif not has_baseline(records[name0].pose, records[name1].pose):
            same = f"names {name0} twice" if name0 == name1 else f"{name0} and {name1} share a camera centre"
            pair.failure = InputError(f"pair {same}: no baseline, so no translation direction to score",
                                      path=pairs_file, kind="no_baseline",
                                      hint="relative pose needs two views from different places").to_record()
        else:
            r0, r1 = records[name0], records[name1]
            pair.item0, pair.item1 = (ImageItem(r.name, root / r.image, r.image) for r in (r0, r1))
            pair.K0, pair.K1 = r0.K, r1.K
            pair.T_0to1 = relative_pose(r0.pose, r1.pose)
        pairs.append(pair)
    if not pairs:
        raise InputError("the pairs file lists no pairs", path=pairs_file, kind="missing_pairs")
    return pairs


def has_baseline(pose0: np.ndarray, pose1: np.ndarray) -> bool:
    """Whether two world-to-camera poses (4, 4) have camera centres apart by more than rounding (1e-9 of the
    larger translation): without, the relative translation, whose direction the protocol scores, is 0."""
    baseline = np.linalg.norm(relative_pose(pose0, pose1)[:3, 3])
    return bool(baseline > 1e-9 * max(np.linalg.norm(pose0[:3, 3]), np.linalg.norm(pose1[:3, 3])))


def failed_errors() -> dict:
    return {"error_deg": float("inf"), "error_R_deg": float("inf"), "error_t_deg": float("inf")}


class PoseProtocol(Protocol):
    """Relative pose AUC over the pairs of a manifest with K and poses."""

    name = "pose"
    summary = "relative pose AUC (MegaDepth-1500 protocol)"
    description = """\
Relative pose AUC@5/10/20 (percent) over the pairs of a manifest (K and world-to-camera pose per image, no
depth needed) made by `labelgen index megadepth` or `labelgen index colmap --allow-missing-depth`, as
LoFTR and LightGlue evaluate MegaDepth-1500: matches (--matcher), then
--estimator opencv: cv2.findEssentialMat RANSAC (threshold --ransac-px over the mean focal length, confidence
0.99999) and recoverPose counting points up to --cheirality-distance baselines away, or --estimator poselib:
PoseLib LO-RANSAC with refinement (Sampson threshold --ransac-px); error = max(rotation, translation direction
angle); a pair without an estimate counts as an infinite error. Writes OUT/results.json, OUT/pairs.csv, OUT/pose_error.png; features
are cached in OUT/cache/ by image content (reruns resume)."""
    columns = (("extractor", "extractor"), ("auc@5", "AUC@5"), ("auc@10", "AUC@10"), ("auc@20", "AUC@20"),
               ("pairs", "pairs"), ("failed", "failed"), ("mean_matches", "matches"),
               ("mean_inliers", "inliers"))
    default_px = DEFAULT_POSE_PX

    def __init__(self, manifest: Path, root: Path, pairs_file: Path | None = None, resize: int | None = None,
                 cheirality_distance: float = CHEIRALITY_DISTANCE, **common):
        super().__init__(**common)
        if resize is not None and resize < 8:
            raise ConfigError(f"--resize {resize}: the long side must be >= 8 px")
        if not cheirality_distance > 0:
            raise ConfigError(f"--cheirality-distance {cheirality_distance}: must be positive")
        self.manifest, self.root, self.pairs_file, self.resize = Path(manifest), Path(root), pairs_file, resize
        self.cheirality_distance = float(cheirality_distance)

    @staticmethod
    def add_arguments(parser) -> None:
        parser.add_argument("--manifest", required=True, type=Path,
                            help="manifest from `labelgen index megadepth` or `labelgen index colmap`")
        parser.add_argument("--root", required=True, type=Path,
                            help="data root the manifest's paths are relative to")
        parser.add_argument("--pairs", type=Path,
                            help="pairs JSON lines {i, j, overlap} (default: MANIFEST.pairs.jsonl)")
        parser.add_argument("--resize", type=int, metavar="LONG_SIDE",
                            help="scale images (and K) down to this long side (default: stored size)")
        parser.add_argument("--ransac-px", type=float, help="RANSAC threshold in pixels (default 0.5 for "
                                                            "opencv, 2 for poselib, glue-factory's)")
        parser.add_argument("--cheirality-distance", type=float, default=CHEIRALITY_DISTANCE, metavar="BASELINES",
                            help="opencv: recoverPose counts points up to this far (default 1e9, what LoFTR "
                                 "means; 50 is what its positional call gets from OpenCV)")

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> PoseProtocol:
        return cls(args.manifest, args.root, args.pairs, args.resize, args.cheirality_distance,
                   estimator=args.estimator,
                   matcher=args.matcher, ransac_px=args.ransac_px, progress=not args.no_progress)

    def load_pairs(self) -> list[PosePair]:
        return load_pose_pairs(self.manifest, self.root, self.pairs_file)

    def failed_row(self, pair: PosePair, failure: dict) -> dict:
        return {"name0": pair.name0, "name1": pair.name1, "matches": 0, "inliers": 0, **failed_errors(),
                "failure": failure}

    def evaluate_pair(self, pair: PosePair, features0: dict, features1: dict, matches) -> dict:
        """Row: name0, name1, error_deg, error_R_deg, error_t_deg (inf when no pose is found), matches,
        inliers, failure (None or a record)."""
        points0 = features0["keypoints"][matches[:, 0]].astype(np.float64)
        points1 = features1["keypoints"][matches[:, 1]].astype(np.float64)
        K0, K1 = detection_camera(pair.K0, features0).K, detection_camera(pair.K1, features1).K
        if self.estimator == "opencv":
            estimate = opencv_relative_pose(points0, points1, K0, K1, self.ransac_px, self.cheirality_distance)
        else:
            estimate = poselib_relative_pose(points0, points1, K0, K1, self.ransac_px)
        row = {"name0": pair.name0, "name1": pair.name1, "matches": len(matches), "inliers": 0}
        if estimate is None:
            kind = "too_few_matches" if len(matches) < MIN_POSE_MATCHES else "no_pose_found"
            return {**row, **failed_errors(), "failure": {"kind": kind, "message": f"{len(matches)} matches"}}
        error, error_R, error_t = pose_error_deg(pair.T_0to1, estimate.R, estimate.t)
        return {**row, "error_deg": error, "error_R_deg": error_R, "error_t_deg": error_t,
                "inliers": int(estimate.inliers.sum()), "failure": None}

    def summarise(self, pairs: list[PosePair], rows: list[dict]) -> dict:
        """{"auc@5", "auc@10", "auc@20" (percent), "pairs" (count), "per_pair": rows}."""
        aucs = error_auc([row["error_deg"] for row in rows], AUC_THRESHOLDS)
        return {**{f"auc@{t}": 100.0 * aucs[t] for t in AUC_THRESHOLDS}, "pairs": len(rows), "per_pair": rows}

    def settings(self) -> dict:
        return {"protocol": "relative_pose", "manifest": str(self.manifest), "root": str(self.root),
                "pairs_file": str(self.pairs_file or pairs_path(self.manifest)), "resize": self.resize,
                "ransac_confidence": RANSAC_CONFIDENCE if self.estimator == "opencv" else None,
                "cheirality_distance": self.cheirality_distance if self.estimator == "opencv" else None,
                "auc_thresholds_deg": list(AUC_THRESHOLDS)}

    def table(self, results: dict[str, dict]) -> list[dict]:
        from .results import pose_table

        return pose_table(results)

    def write_outputs(self, out: Path, results: dict[str, dict]) -> list[Path]:
        from .plots import pose_curve_png
        from .results import write_pairs_csv

        write_pairs_csv(out / PAIRS_CSV, results)
        pose_curve_png(out / CURVE_PNG, {name: [row["error_deg"] for row in result["per_pair"]]
                                         for name, result in results.items()})
        return [out / PAIRS_CSV, out / CURVE_PNG]
