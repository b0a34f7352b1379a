"""HPatches (hpatches-sequences-release layout): mean matching accuracy of the matches at 1..10 px, by
reprojecting image 1's keypoints through H_1_k (D2-Net's protocol, its 8 excluded sequences skipped), and
homography AUC of the mean corner error after RANSAC (OpenCV's findHomography or PoseLib's LO-RANSAC).
Illumination (i_) and viewpoint (v_) sequences are reported separately and together."""
from __future__ import annotations

import argparse
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..ops.camera import grid_points
from .estimators import DEFAULT_HOMOGRAPHY_PX, HOMOGRAPHY, MIN_HOMOGRAPHY_MATCHES
from .feature_layout import grids
from .images import ImageItem
from .metrics import (
    MMA_THRESHOLDS,
    SPLITS,
    apply_homography,
    corner_error,
    error_auc,
    match_accuracy,
    mean_accuracy,
)
from .protocol import Protocol

# high-resolution sequences D2-Net (Dusmanu et al., CVPR 2019) leaves out: 108 remain, 52 i_ + 56 v_
EXCLUDED_SEQUENCES = ("i_contruction", "i_crownnight", "i_dc", "i_pencils", "i_whitebuilding",
                      "v_artisans", "v_astronautis", "v_talent")
MMA_KEYS = tuple(str(t) for t in MMA_THRESHOLDS)
IMAGE_SUFFIXES = (".ppm", ".png")  # the release's; .png: a lossless copy, as some mirrors ship it
IMAGES_HINT = "each HPatches sequence holds 1.ppm .. 6.ppm (or the same images as .png)"
MMA_PNG = "mma.png"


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

    @property
    def items(self) -> tuple[ImageItem, ImageItem]:
        return self.item1, self.item_k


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
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy warns on an empty file, which the shape check refuses
            H = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except ValueError as err:  # also UnicodeDecodeError: a binary file
        raise InputError(f"not a numeric 3x3 matrix: {err}", path=path, kind="bad_homography") from None
    if H.shape != (3, 3):
        what = "an empty file" if H.size == 0 else f"{H.shape[0]} line(s) of {H.shape[1]} number(s)"
        raise InputError(f"expected a 3x3 matrix (three lines of three numbers), got {what}", path=path,
                         kind="bad_homography")
    if not np.isfinite(H).all():
        raise InputError("the matrix holds NaN or infinite values", path=path, kind="bad_homography")
    if abs(np.linalg.det(H)) < 1e-12:
        raise InputError(f"the matrix is singular (determinant {np.linalg.det(H):.3g})", path=path,
                         kind="bad_homography")
    return H


def sequence_image(folder: Path, k: int) -> Path:
    """folder/k.ppm, else folder/k.png when only that exists (a missing one: k.ppm)."""
    paths = [folder / f"{k}{suffix}" for suffix in IMAGE_SUFFIXES]
    return next((path for path in paths if path.exists()), paths[0])


def load_homography_pairs(root: Path) -> list[HomographyPair]:
    """The five pairs (1, k), k = 2..6, of every kept sequence; a missing or bad H file, or a missing image, is
    the pair's failure."""
    root = Path(root)
    pairs = []
    for sequence in list_sequences(root):
        paths = [sequence_image(root / sequence, k) for k in range(1, 7)]
        items = [ImageItem(f"{sequence}/{k}", path, f"{sequence}/{path.name}") for k, path in enumerate(paths, 1)]
        for k in range(2, 7):
            pair = HomographyPair(sequence, k, items[0], items[k - 1])
            try:
                pair.H = read_homography(root / sequence / f"H_1_{k}")
                missing = next((item.path for item in pair.items if not item.path.exists()), None)
                if missing is not None:
                    raise InputError("image file not found", path=missing, kind="missing_image", hint=IMAGES_HINT)
            except InputError as err:
                pair.failure = err.to_record()
            pairs.append(pair)
    return pairs


def native_keypoints(features: dict) -> np.ndarray:
    """Keypoints (N,2) carried from the grid they were detected on back to the stored image's pixels."""
    native_hw, grid_hw = grids(features)
    if native_hw == grid_hw:
        return features["keypoints"].astype(np.float64)
    return grid_points(features["keypoints"], grid_hw, native_hw)


def accuracy(distances) -> dict[str, float]:
    """{"1".."10": fraction of matches within that many px} of one pair (0 without matches)."""
    return {str(t): value for t, value in match_accuracy(distances, MMA_THRESHOLDS).items()}


def _thresholds(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not values or not all(math.isfinite(v) and v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"thresholds must be finite positive numbers, got {text!r}")
    return values


def _summary(rows: list[dict], auc_px) -> dict:
    aucs = error_auc([row["corner_error_px"] for row in rows], auc_px)
    mma = mean_accuracy([row["accuracy"] for row in rows], MMA_KEYS)
    return {"mma": {key: 100.0 * value for key, value in mma.items()},
            **{f"auc@{t:g}": 100.0 * aucs[t] for t in auc_px}}


class HomographyProtocol(Protocol):
    """HPatches MMA and homography AUC."""

    name = "homography"
    summary = "HPatches MMA and homography AUC"
    description = """\
HPatches (hpatches-sequences-release: i_*/ and v_*/ with 1.ppm..6.ppm (or .png) and H_1_2..H_1_6; D2-Net's 8
excluded sequences skipped): MMA at 1..10 px of the matches (--matcher), reprojecting image 1's keypoints through H_1_k,
and homography AUC of the mean error of the image corners (0,0), (W,0), (W,H), (0,H) after RANSAC (--estimator
opencv: cv2.findHomography, poselib: PoseLib LO-RANSAC); illumination (i), viewpoint (v) and all.
Writes OUT/results.json and OUT/mma.png; features are cached in OUT/cache/ by image content (reruns resume)."""
    default_px = DEFAULT_HOMOGRAPHY_PX

    def __init__(self, root: Path, auc_px=(1.0, 3.0, 5.0), **common):
        super().__init__(**common)
        self.root, self.auc_px = Path(root), tuple(auc_px)
        self.columns = (("extractor", "extractor"), ("split", "split"),
                        *((f"mma@{t}", f"MMA@{t}") for t in (1, 3, 5, 10)),
                        *((f"auc@{t:g}", f"AUC@{t:g}") for t in self.auc_px), ("sequences", "sequences"))

    @staticmethod
    def add_arguments(parser) -> None:
        parser.add_argument("--root", required=True, type=Path, help="the hpatches-sequences-release folder")
        parser.add_argument("--ransac-px", type=float, help="RANSAC threshold, px (default 3)")
        parser.add_argument("--auc-px", type=_thresholds, default=(1.0, 3.0, 5.0),
                            help="corner-error AUC thresholds, px (default 1,3,5; the paper's table: 2,5)")

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> HomographyProtocol:
        return cls(args.root, args.auc_px, estimator=args.estimator, matcher=args.matcher,
                   ransac_px=args.ransac_px, progress=not args.no_progress)

    def load_pairs(self) -> list[HomographyPair]:
        return load_homography_pairs(self.root)

    def failed_row(self, pair: HomographyPair, failure: dict) -> dict:
        return {"image": pair.index, "matches": 0, "inliers": 0, "accuracy": accuracy([]),
                "corner_error_px": float("inf"), "failure": failure}

    def evaluate_pair(self, pair: HomographyPair, features1: dict, features_k: dict, matches) -> dict:
        """Row: image k, matches, inliers, accuracy {"1".."10": fraction}, corner_error_px (inf without an
        estimate), failure."""
        points1 = native_keypoints(features1)[matches[:, 0]]
        points_k = native_keypoints(features_k)[matches[:, 1]]
        distances = np.linalg.norm(apply_homography(pair.H, points1) - points_k, axis=1)
        row = {"image": pair.index, "matches": len(matches), "inliers": 0,
               "accuracy": accuracy(distances), "corner_error_px": float("inf"), "failure": None}
        estimate = HOMOGRAPHY[self.estimator](points1, points_k, self.ransac_px)
        if estimate is None:
            kind = "too_few_matches" if len(matches) < MIN_HOMOGRAPHY_MATCHES else "no_homography_found"
            return {**row, "failure": {"kind": kind, "message": f"{len(matches)} matches"}}
        size = tuple(int(v) for v in features1["native_size"])
        return {**row, "inliers": int(estimate.inliers.sum()),
                "corner_error_px": corner_error(estimate.H, pair.H, size)}

    def summarise(self, pairs: list[HomographyPair], rows: list[dict]) -> dict:
        """{"mma": {"1".."10": percent}, "auc@1", "auc@3", "auc@5" (percent), "sequences" (count), "i" and "v"
        (the same per split), "per_sequence": [{"name", "split", "mma", "pairs": rows}]}. A pair that cannot
        be evaluated scores accuracy 0 and an infinite corner error."""
        by_sequence: dict[str, list[dict]] = {}
        for pair, row in zip(pairs, rows):
            by_sequence.setdefault(pair.sequence, []).append(row)
        per_sequence = [{"name": name, "split": name[0], **_summary(rows, self.auc_px), "pairs": rows}
                        for name, rows in by_sequence.items()]
        result = {**_summary(rows, self.auc_px), "sequences": len(per_sequence)}
        for split in SPLITS:
            split_rows = [row for sequence in per_sequence if sequence["split"] == split
                          for row in sequence["pairs"]]
            result[split] = {**_summary(split_rows, self.auc_px),
                             "sequences": sum(sequence["split"] == split for sequence in per_sequence)}
        return {**result, "per_sequence": per_sequence}

    def settings(self) -> dict:
        return {"protocol": "hpatches", "root": str(self.root), "excluded": list(EXCLUDED_SEQUENCES),
                "mma_thresholds_px": list(MMA_THRESHOLDS), "auc_thresholds_px": list(self.auc_px)}

    def table(self, results: dict[str, dict]) -> list[dict]:
        from .results import homography_table

        return homography_table(results, self.auc_px)

    def write_outputs(self, out: Path, results: dict[str, dict]) -> list[Path]:
        from .plots import mma_png

        mma_png(out / MMA_PNG, results)
        return [out / MMA_PNG]
