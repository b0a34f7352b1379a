"""HPatches (hpatches-sequences-release layout): mean matching accuracy of mutual-NN matches at 1..10 px, by
reprojecting image 1's keypoints through H_1_k (D2-Net's protocol, its 8 excluded sequences skipped), and
homography AUC of the mean corner error after cv2.findHomography RANSAC. Illumination (i_) and viewpoint (v_)
sequences are reported separately and together."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..ops.resize import scale_K
from .extractors import ImageItem
from .matching import mutual_nn
from .metrics import apply_homography, corner_error, error_auc, match_accuracy, mean_accuracy

# high-resolution sequences D2-Net (Dusmanu et al., CVPR 2019) leaves out: 108 remain, 52 i_ + 56 v_
EXCLUDED_SEQUENCES = ("i_contruction", "i_crownnight", "i_dc", "i_pencils", "i_whitebuilding",
                      "v_artisans", "v_astronautis", "v_talent")
MMA_THRESHOLDS = tuple(range(1, 11))
MMA_KEYS = tuple(str(t) for t in MMA_THRESHOLDS)
SPLITS = {"i": "illumination", "v": "viewpoint"}
IMAGE_SUFFIX = ".ppm"


@dataclass
class HomographyPair:
    """Image 1 and image k of a sequence; H (3,3) maps image 1 pixels to image k (None with a failure)."""

    sequence: str
    index: int
    item1: ImageItem
    item_k: ImageItem
    H: np.ndarray | None = None
    failure: dict | None = None

    @property
    def split(self) -> str:
        return self.sequence[0]


def list_sequences(root: Path) -> list[str]:
    """Sorted i_* / v_* folder names under root, without EXCLUDED_SEQUENCES."""
    root = Path(root)
    if not root.is_dir():
        raise InputError("HPatches folder not found", path=root, kind="missing_input",
                         hint="pass the hpatches-sequences-release folder (i_*/ and v_*/ sequences)")
    names = sorted(p.name for p in root.iterdir() if p.is_dir() and p.name[:2] in ("i_", "v_"))
    kept = [name for name in names if name not in EXCLUDED_SEQUENCES]
    if not kept:
        raise InputError("no i_* or v_* sequence folders", path=root, kind="missing_input",
                         hint="expected the hpatches-sequences-release layout")
    return kept


def read_homography(path: Path) -> np.ndarray:
    """A 3x3 whitespace-separated homography file; InputError kind missing_homography / bad_homography."""
    if not path.is_file():
        raise InputError("homography file not found", path=path, kind="missing_homography",
                         hint="each HPatches sequence holds H_1_2 .. H_1_6")
    try:
        H = np.loadtxt(path, dtype=np.float64)
    except ValueError as err:
        raise InputError(f"not a numeric 3x3 matrix: {err}", path=path, kind="bad_homography") from None
    if H.shape != (3, 3) or not np.isfinite(H).all() or abs(np.linalg.det(H)) < 1e-12:
        raise InputError(f"expected a finite invertible 3x3 matrix, got shape {H.shape}", path=path,
                         kind="bad_homography")
    return H


def load_homography_pairs(root: Path) -> list[HomographyPair]:
    """The five pairs (1, k), k = 2..6, of every kept sequence; a missing or bad H file is the pair's
    failure."""
    root = Path(root)
    pairs = []
    for sequence in list_sequences(root):
        files = [f"{k}{IMAGE_SUFFIX}" for k in range(1, 7)]
        items = [ImageItem(f"{sequence}/{k}", root / sequence / name, f"{sequence}/{name}")
                 for k, name in enumerate(files, start=1)]
        for k in range(2, 7):
            pair = HomographyPair(sequence, k, items[0], items[k - 1])
            try:
                pair.H = read_homography(root / sequence / f"H_1_{k}")
            except InputError as err:
                pair.failure = err.to_record()
            pairs.append(pair)
    return pairs


def native_keypoints(features: dict) -> np.ndarray:
    """Keypoints (N,2) carried from the grid they were detected on back to the stored image's pixels."""
    (w0, h0), (w, h) = features["native_size"], features["image_size"]
    if (w0, h0) == (w, h):
        return features["keypoints"].astype(np.float64)
    to_grid = scale_K(np.eye(3), (int(h0), int(w0)), (int(h), int(w)))  # the pixel map native -> grid
    return apply_homography(np.linalg.inv(to_grid), features["keypoints"])


def accuracy(distances) -> dict[str, float]:
    """{"1".."10": fraction of matches within that many px} of one pair (0 without matches)."""
    return {str(t): value for t, value in match_accuracy(distances, MMA_THRESHOLDS).items()}


def evaluate_pair(pair: HomographyPair, features1: dict, features_k: dict, ransac_px: float) -> dict:
    """One pair row: image k, matches, inliers, accuracy {"1".."10": fraction}, corner_error_px (inf without
    an estimate), failure."""
    import cv2

    matches = mutual_nn(features1["descriptors"], features_k["descriptors"])
    points1 = native_keypoints(features1)[matches[:, 0]]
    points_k = native_keypoints(features_k)[matches[:, 1]]
    distances = np.linalg.norm(apply_homography(pair.H, points1) - points_k, axis=1)
    row = {"image": pair.index, "matches": len(matches), "inliers": 0,
           "accuracy": accuracy(distances), "corner_error_px": float("inf"), "failure": None}
    if len(matches) < 4:
        return {**row, "failure": {"kind": "too_few_matches", "message": f"{len(matches)} matches"}}
    H_est, mask = cv2.findHomography(points1, points_k, cv2.RANSAC, ransac_px)
    if H_est is None:
        return {**row, "failure": {"kind": "no_homography_found", "message": f"{len(matches)} matches"}}
    return {**row, "inliers": int(mask.sum()),
            "corner_error_px": corner_error(H_est, pair.H, tuple(int(v) for v in features1["native_size"]))}


def _summary(rows: list[dict], auc_px) -> dict:
    aucs = error_auc([row["corner_error_px"] for row in rows], auc_px)
    mma = mean_accuracy([row["accuracy"] for row in rows], MMA_KEYS)
    return {"mma": {key: 100.0 * value for key, value in mma.items()},
            **{f"auc@{t:g}": 100.0 * aucs[t] for t in auc_px}}


def evaluate_homography(pairs: list[HomographyPair], source, *, ransac_px: float = 3.0, auc_px=(1, 3, 5),
                        progress: bool = True) -> dict:
    """{"mma": {"1".."10": percent}, "auc@1", "auc@3", "auc@5" (percent), "sequences" (count), "i" and "v"
    (the same per split), "per_sequence": [{"name", "split", "mma", "pairs": rows}]}. A pair that cannot be
    evaluated scores accuracy 0 and an infinite corner error."""
    from tqdm import tqdm

    by_sequence: dict[str, list[dict]] = {}
    for pair in tqdm(pairs, desc=f"homography {source.extractor.name}", disable=not progress):
        failed = {"image": pair.index, "matches": 0, "inliers": 0,
                  "accuracy": accuracy([]), "corner_error_px": float("inf")}
        if pair.failure is not None:
            row = {**failed, "failure": pair.failure}
        else:
            try:
                row = evaluate_pair(pair, source.get(pair.item1), source.get(pair.item_k), ransac_px)
            except InputError as err:
                row = {**failed, "failure": err.to_record()}
        by_sequence.setdefault(pair.sequence, []).append(row)
    per_sequence = [{"name": name, "split": name[0], **_summary(rows, auc_px), "pairs": rows}
                    for name, rows in by_sequence.items()]
    all_rows = [row for sequence in per_sequence for row in sequence["pairs"]]
    result = {**_summary(all_rows, auc_px), "sequences": len(per_sequence)}
    for split in SPLITS:
        rows = [row for sequence in per_sequence if sequence["split"] == split for row in sequence["pairs"]]
        result[split] = {**_summary(rows, auc_px),
                         "sequences": sum(sequence["split"] == split for sequence in per_sequence)}
    return {**result, "per_sequence": per_sequence}
