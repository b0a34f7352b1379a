"""What both indexers share: the result type, cheap per-sample checks, segmentation folder detection."""
from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files.atomic import write_json_atomic
from .depth import depth_size
from .grid import check_aspect, intrinsics_file, validate_K, validate_pose
from .images import image_size
from .manifest import SampleRecord, pairs_path, problems_path, valid_overlap, write_manifest, write_pairs
from .normals import NORMAL_FORMATS
from .policy import check_pixels, input_file

log = logging.getLogger("labelgen.io")

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
MISSING_DEPTH_HINT = "some MegaDepth images have no depth; such samples are left out"


@dataclass
class IndexResult:
    """records: usable samples; pairs: (name_i, name_j, overlap) between records; problems: JSON records of
    the samples (or files) left out, each with "kind", "message", "path", "hint" and, where known, "name";
    directed_overlaps: (name_i, name_j) of a pair -> (overlap of i, overlap of j) where the two directions
    differ (the share of i's points that j sees, and of j's that i sees), written beside the pair."""

    records: list[SampleRecord] = field(default_factory=list)
    pairs: list[tuple[str, str, float]] = field(default_factory=list)
    problems: list[dict] = field(default_factory=list)
    directed_overlaps: dict[tuple[str, str], tuple[float, float]] = field(default_factory=dict)

    def add_problem(self, error: InputError, name: str | None = None) -> None:
        self.problems.append({**error.to_record(), "name": name})

    def problem_counts(self) -> dict[str, int]:
        return dict(sorted(Counter(problem["kind"] for problem in self.problems).items()))

    def keep_pairs_between_records(self) -> None:
        """Drop pairs that name a sample which is not a record (or one sample twice); a pair whose overlap is
        not a fraction in [0, 1] (NaN, negative, above 1) is dropped as a "bad_pair" problem. Repeated pairs
        are kept as listed (an evaluation counts each entry; drop_duplicate_pairs is for training)."""
        names, kept = {record.name for record in self.records}, []
        for i, j, overlap in self.pairs:
            if not valid_overlap(overlap):
                self.add_problem(InputError(f"pair {i} - {j} has overlap {overlap}, not a fraction in [0, 1]",
                                            kind="bad_pair", hint="fix the pair list's overlap values"))
            elif i in names and j in names and i != j:
                kept.append((i, j, overlap))
        self.pairs = kept

    def repeated_pairs(self) -> Counter:
        """{frozenset({name_i, name_j}): times listed} of the pairs listed more than once (either order)."""
        counts = Counter(frozenset((i, j)) for i, j, _ in self.pairs)
        return Counter({key: count for key, count in counts.items() if count > 1})

    def drop_duplicate_pairs(self) -> int:
        """Keep the first entry of each pair (either order), as a training pair index wants; returns how many
        entries were dropped."""
        seen, kept = set(), []
        for i, j, overlap in self.pairs:
            if frozenset((i, j)) not in seen:
                seen.add(frozenset((i, j)))
                kept.append((i, j, overlap))
        dropped, self.pairs = len(self.pairs) - len(kept), kept
        return dropped

    def pairs_summary(self) -> str:
        """How many pairs, and whether some image pair is listed more than once: "1500 as listed (12 listed
        twice)"."""
        repeated = self.repeated_pairs()
        if not repeated:
            return str(len(self.pairs))
        times = "twice" if max(repeated.values()) == 2 else "more than once"
        return f"{len(self.pairs)} as listed ({len(repeated)} listed {times})"

    def write(self, manifest_path) -> list[Path]:
        """Write FILE.jsonl, FILE.pairs.jsonl and FILE.problems.json; return the three paths."""
        manifest_path = Path(manifest_path)
        write_manifest(manifest_path, self.records)
        write_pairs(pairs_path(manifest_path), self.pairs, self.directed_overlaps)
        write_json_atomic(problems_path(manifest_path), self.problems)
        return [manifest_path, pairs_path(manifest_path), problems_path(manifest_path)]


def check_record(root: Path, record: SampleRecord, *,
                 require_depth: bool = True,
                 missing_depth_hint: str = MISSING_DEPTH_HINT) -> tuple[np.ndarray, np.ndarray | None]:
    """Cheap checks that a record can be loaded: files exist, h5/npy/PNG/EXR headers readable, sizes agree
    in aspect, K present and valid with its principal point inside the image. Reads no pixel data.
    require_depth=False accepts a record without depth (evaluation manifests need only images, K and poses).
    Returns K float64 (3, 3) and pose float64 (4, 4) or None."""
    image_path = root / record.image
    image_hw = image_size(image_path)
    check_pixels(image_hw, path=image_path, what="image")
    if record.depth is None and require_depth:
        raise InputError(f"no depth map found for {record.name}", path=image_path, kind="missing_depth",
                         hint=missing_depth_hint)
    if record.depth is not None:
        depth_path = root / record.depth
        depth_hw = depth_size(depth_path, record.depth_format)
        check_pixels(depth_hw, path=depth_path, what="depth")
        check_aspect(depth_hw, image_hw, path=depth_path, what="depth")
    aux = [(record.normals, "normal map", "missing_normals"),
           (record.segmentation, "segmentation", "missing_segmentation")]
    for entry, what, missing_kind in aux:
        if entry is None:
            continue
        folder = entry is record.normals and NORMAL_FORMATS[entry["format"]].folder
        path = input_file(root / entry["path"], what=what, missing_kind=missing_kind, folder=folder)
        for key in ("json", "vocabulary"):
            if key in entry:
                input_file(root / entry[key], what=f"{what} {key}", missing_kind=missing_kind)
        if path.suffix.lower() == ".png":
            size = image_size(path)
            check_pixels(size, path=path, what=what)
            check_aspect(size, image_hw, path=path, what=what)
    if record.K is None:
        raise InputError(f"no intrinsics for {record.name}", path=image_path, kind="no_intrinsics",
                         hint="labels from depth need K: give a scene_info (MegaDepth), cameras.json or fov.json")
    K = validate_K(record.K, path=image_path, where=f"K of {record.name}", source=intrinsics_file(record, root))
    pose = validate_pose(record.pose, path=image_path, where=f"pose of {record.name}")
    H, W = image_hw
    if not (0 < K[0, 2] < W and 0 < K[1, 2] < H):
        raise InputError(f"principal point ({K[0, 2]:.1f}, {K[1, 2]:.1f}) lies outside the {W}x{H} image",
                         path=image_path, kind="bad_intrinsics",
                         hint=f"K does not belong to this image size (resized image?); K was read from "
                              f"{intrinsics_file(record, root) or 'the manifest'}")
    return K, pose


def add_checked(result: IndexResult, root: Path, record: SampleRecord, *, require_depth: bool = True,
                missing_depth_hint: str = MISSING_DEPTH_HINT) -> None:
    """Append `record` (K and pose as float64 arrays) to the result if it passes check_record, else log
    its problem. Without require_depth, a depth path naming no file is dropped from the record. An unforeseen
    error is the sample's problem too ("internal_error", traceback logged): one odd file never stops the index."""
    if not require_depth and record.depth is not None and not (root / record.depth).is_file():
        record.depth = record.depth_format = None
    try:
        record.K, record.pose = check_record(root, record, require_depth=require_depth,
                                             missing_depth_hint=missing_depth_hint)
    except InputError as err:
        result.add_problem(err, record.name)
    except Exception as err:  # recorded with its traceback, the index goes on
        log.exception("unexpected error while checking %s", record.name)
        result.add_problem(InputError(f"{type(err).__name__}: {err}", path=root / record.image,
                                      kind="internal_error", hint="a labelgen bug or an unforeseen input; "
                                                                  "see the traceback logged above"), record.name)
    else:
        result.records.append(record)
