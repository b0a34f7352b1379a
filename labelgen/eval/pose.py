"""Relative pose on image pairs with known K and world-to-camera poses (the MegaDepth-1500 protocol of LoFTR
and LightGlue): mutual-NN matches, essential matrix by OpenCV RANSAC with the pixel threshold divided by the
mean focal length, recoverPose, error = max(rotation error, translation direction error), AUC@5/10/20."""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.manifest import pairs_path, read_manifest, read_pairs
from ..ops.resize import scale_K
from .extractors import ImageItem
from .matching import mutual_nn
from .metrics import error_auc, pose_error_deg, relative_pose

AUC_THRESHOLDS = (5, 10, 20)
RANSAC_CONFIDENCE = 0.99999
MIN_MATCHES = 5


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


def load_pose_pairs(manifest: Path, root: Path, pairs_file: Path | None = None) -> list[PosePair]:
    """Pairs of a manifest (from `pairs_file`, else the manifest's FILE.pairs.jsonl) with their images, K and
    relative pose. A pair naming an unknown sample or one without a pose is kept with its failure."""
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
        else:
            r0, r1 = records[name0], records[name1]
            pair.item0, pair.item1 = (ImageItem(r.name, root / r.image, r.image) for r in (r0, r1))
            pair.K0, pair.K1 = r0.K, r1.K
            pair.T_0to1 = relative_pose(r0.pose, r1.pose)
        pairs.append(pair)
    if not pairs:
        raise InputError("the pairs file lists no pairs", path=pairs_file, kind="missing_pairs")
    return pairs


def grid_K(K: np.ndarray, features: dict) -> np.ndarray:
    """K (3,3) of the native image carried onto the grid the features were detected on."""
    (w0, h0), (w, h) = features["native_size"], features["image_size"]
    return scale_K(K, (int(h0), int(w0)), (int(h), int(w)))


def estimate_relative_pose(points0: np.ndarray, points1: np.ndarray, K0: np.ndarray, K1: np.ndarray,
                           threshold_px: float, confidence: float = RANSAC_CONFIDENCE):
    """(R (3,3), t (3,), inlier mask (M,) bool) from matched pixels (M,2) of two cameras, or None when RANSAC
    finds no essential matrix. The RANSAC threshold is threshold_px over the mean focal length."""
    import cv2

    if len(points0) < MIN_MATCHES:
        return None
    focal = np.mean([K0[0, 0], K0[1, 1], K1[0, 0], K1[1, 1]])
    normalised0 = (points0 - K0[:2, 2]) / K0[[0, 1], [0, 1]]
    normalised1 = (points1 - K1[:2, 2]) / K1[[0, 1], [0, 1]]
    try:
        E, mask = cv2.findEssentialMat(normalised0, normalised1, np.eye(3), method=cv2.RANSAC, prob=confidence,
                                       threshold=threshold_px / focal)
    except cv2.error:  # degenerate matches (a weak model's) can fail an assertion inside the 5-point solver
        return None
    if E is None or mask is None:
        return None
    best = None
    for candidate in np.split(E, len(E) // 3):  # up to 10 solutions stacked (3k, 3)
        count, R, t, _ = cv2.recoverPose(candidate, normalised0, normalised1, np.eye(3), mask=mask.copy())
        if best is None or count > best[0]:
            best = (count, R, t.ravel())
    return best[1], best[2], mask.ravel() > 0


def evaluate_pair(pair: PosePair, features0: dict, features1: dict, ransac_px: float) -> dict:
    """One per_pair row: name0, name1, error_deg, error_R_deg, error_t_deg (inf when no pose is found),
    matches, inliers, failure (None or a record)."""
    matches = mutual_nn(features0["descriptors"], features1["descriptors"])
    row = {"name0": pair.name0, "name1": pair.name1, "matches": len(matches), "inliers": 0}
    points0 = features0["keypoints"][matches[:, 0]].astype(np.float64)
    points1 = features1["keypoints"][matches[:, 1]].astype(np.float64)
    K0, K1 = grid_K(pair.K0, features0), grid_K(pair.K1, features1)
    estimate = estimate_relative_pose(points0, points1, K0, K1, ransac_px)
    if estimate is None:
        kind = "too_few_matches" if len(matches) < MIN_MATCHES else "no_pose_found"
        return {**row, **failed_errors(), "failure": {"kind": kind, "message": f"{len(matches)} matches"}}
    R, t, inliers = estimate
    error, error_R, error_t = pose_error_deg(pair.T_0to1, R, t)
    return {**row, "error_deg": error, "error_R_deg": error_R, "error_t_deg": error_t,
            "inliers": int(inliers.sum()), "failure": None}


def failed_errors() -> dict:
    return {"error_deg": float("inf"), "error_R_deg": float("inf"), "error_t_deg": float("inf")}


def evaluate_pose(pairs: list[PosePair], source, *, ransac_px: float = 0.5, progress: bool = True) -> dict:
    """{"auc@5", "auc@10", "auc@20" (percent), "pairs" (count), "per_pair": rows} over all pairs; a pair that
    cannot be evaluated (bad image, unknown sample, no pose found) counts as an infinite error."""
    from tqdm import tqdm

    rows = []
    for pair in tqdm(pairs, desc=f"pose {source.extractor.name}", disable=not progress):
        base = {"name0": pair.name0, "name1": pair.name1, "matches": 0, "inliers": 0, **failed_errors()}
        if pair.failure is not None:
            rows.append({**base, "failure": pair.failure})
            continue
        try:
            features0, features1 = source.get(pair.item0), source.get(pair.item1)
        except InputError as err:
            rows.append({**base, "failure": err.to_record()})
            continue
        rows.append(evaluate_pair(pair, features0, features1, ransac_px))
    aucs = error_auc([row["error_deg"] for row in rows], AUC_THRESHOLDS)
    failed = sum(row["failure"] is not None for row in rows)
    if failed:
        print(f"labelgen eval pose: {source.extractor.name}: {failed} of {len(rows)} pairs failed",
              file=sys.stderr)
    return {**{f"auc@{t}": 100.0 * aucs[t] for t in AUC_THRESHOLDS}, "pairs": len(rows), "per_pair": rows}
