"""Visual localization (hloc's pipeline, the visuallocalization.net protocol): the reference model's points are
re-triangulated from the extractor's own keypoints on its images at the reference poses (COLMAP's two-view
verification, then pycolmap.triangulate_points), each query is matched against its retrieved reference images,
its matches to triangulated keypoints give 2D-3D correspondences, and pycolmap.estimate_and_refine_absolute_pose
gives its pose. Scores: the share of queries within (0.25 m, 2 deg), (0.5 m, 5 deg), (5 m, 10 deg) of the truth,
per condition. Leave-one-out: every registered image of a model is a query against the model without it."""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..errors import ConfigError, InputError
from .colmap_db import (
    DATABASE_FILE,
    PAIRS_FILE,
    VERIFY_PX,
    colmap_keypoints,
    quiet_colmap,
    verify_matches,
    write_database,
    write_pair_list,
)
from .colmap_models import image_items, posed_model, read_reference
from .features import cache_folder
from .images import ImageItem
from .localization_io import read_condition, read_poses, read_queries, read_retrieval, write_poses
from .localize import Localizer
from .protocol import Protocol
from .reference_pairs import covisible_neighbours, reference_pairs

THRESHOLDS = ((0.25, 2.0), (0.5, 5.0), (5.0, 10.0))  # (metres, degrees): Aachen's three accuracy bins
SHARE_KEYS = tuple(f"{m:g}m,{d:g}deg" for m, d in THRESHOLDS)
ALL = "all"
POSES_FILE, SHARES_PNG = "poses.txt", "localization.png"
COLMAP_DIR = "colmap"


@dataclass
class Query:
    """One query: its image, camera (pycolmap.Camera; None: no intrinsics given), true world-to-camera (4, 4)
    or None, retrieved reference images, the reference image it is (leave-one-out) and why it cannot be run."""

    name: str
    item: ImageItem
    camera: object = None
    truth: np.ndarray | None = None
    retrieved: list[str] = field(default_factory=list)
    held_out: str | None = None
    failure: dict | None = None


@dataclass
class LocalizationTask:
    """The reference (posed, no points: what is re-triangulated), its images, the reference pairs matched for
    the triangulation, the queries and the conditions (name -> query names)."""

    reference: object
    db_items: list[ImageItem]
    db_pairs: list[tuple[str, str]]
    queries: list[Query]
    conditions: dict[str, set[str]]


def shares(rows: list[dict]) -> dict[str, float | None]:
    """Percent of `rows` within each threshold (a failed query counts as outside every one); None without rows."""
    if not rows:
        return dict.fromkeys(SHARE_KEYS)
    hits = {key: 0 for key in SHARE_KEYS}
    for row in rows:
        if row["failure"] is None:
            for key, (metres, degrees) in zip(SHARE_KEYS, THRESHOLDS):
                hits[key] += row["position_error"] <= metres and row["rotation_error_deg"] <= degrees
    return {key: 100.0 * n / len(rows) for key, n in hits.items()}


class LocalizationProtocol(Protocol):
    """Absolute pose of query images against a reference COLMAP model, per extractor."""

    name = "localization"
    unit = "query"
    default_max_keypoints = 10_000  # the paper's (and visuallocalization.net's) cap for Aachen Day-Night
    summary = "visual localization against a COLMAP model (Aachen protocol, leave-one-out)"
    description = """\
Visual localization (hloc's pipeline, visuallocalization.net's scores): --reference MODEL's points are
re-triangulated from each extractor's keypoints at the model's poses (database and two-view verification as in
`eval reconstruction`, pycolmap.triangulate_points), each query of --queries (hloc's queries_with_intrinsics.txt)
is matched against its reference images in --retrieval (`query db_image` a line), and
pycolmap.estimate_and_refine_absolute_pose (RANSAC at --ransac-px, default 12, hloc's) gives its pose. With
--gt POSES (`name qw qx qy qz tx ty tz`, world-to-camera) the shares of queries within (0.25 m, 2 deg), (0.5 m,
5 deg), (5 m, 10 deg) are reported, overall and per --condition NAME=LIST. --leave-one-out localises every image
of the model against the model without it (its --neighbours most covisible images retrieved), the truth being its
own pose. Writes OUT/results.json, OUT/localization.png and OUT/colmap/<extractor>/poses.txt (the submission
format)."""
    columns = (("extractor", "extractor"), ("condition", "condition"),
               *((key, f"({m:g}m,{d:g}deg) %") for key, (m, d) in zip(SHARE_KEYS, THRESHOLDS)),
               ("queries", "queries"), ("failed", "failed"), ("median_position_error", "median m"),
               ("median_rotation_error_deg", "median deg"))
    estimators = ("colmap",)
    default_px: ClassVar[dict[str, float]] = {"colmap": 12.0}

    def __init__(self, reference: Path, images: Path, *, queries: Path | None = None,
                 retrieval: Path | None = None, gt: Path | None = None, conditions: list[str] = (),
                 leave_one_out: bool = False, neighbours: int = 10, **common):
        super().__init__(**common)
        if leave_one_out == (queries is not None):
            raise ConfigError("pass --queries FILE with --retrieval FILE, or --leave-one-out (not both)")
        if queries is not None and retrieval is None:
            raise ConfigError("--queries needs --retrieval FILE (`query db_image` a line, hloc's pairs)")
        if neighbours < 1:
            raise ConfigError(f"--neighbours {neighbours}: must be >= 1")
        self.reference_dir, self.root = Path(reference), Path(images)
        self.queries_file, self.retrieval_file, self.gt_file = queries, retrieval, gt
        self.condition_specs, self.leave_one_out, self.neighbours = list(conditions), leave_one_out, neighbours

    @staticmethod
    def add_arguments(parser) -> None:
        parser.add_argument("--reference", required=True, type=Path, metavar="MODEL",
                            help="COLMAP model of the reference images (poses and intrinsics)")
        parser.add_argument("--images", required=True, type=Path,
                            help="folder the model's and the queries' image names are relative to")
        parser.add_argument("--queries", type=Path, help="queries with intrinsics (`name MODEL W H params...`)")
        parser.add_argument("--retrieval", type=Path, help="retrieval pairs `query db_image` (hloc's format)")
        parser.add_argument("--gt", type=Path, help="true query poses `name qw qx qy qz tx ty tz`")
        parser.add_argument("--condition", action="append", default=[], metavar="NAME=LIST",
                            help="a query list scored on its own (e.g. day=day.txt; repeatable)")
        parser.add_argument("--leave-one-out", action="store_true",
                            help="every model image is a query against the model without it")
        parser.add_argument("--neighbours", type=int, default=10,
                            help="leave-one-out: most covisible reference images retrieved (default 10)")
        parser.add_argument("--ransac-px", type=float, help="absolute pose RANSAC threshold, px (default 12)")

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> LocalizationProtocol:
        return cls(args.reference, args.images, queries=args.queries, retrieval=args.retrieval, gt=args.gt,
                   conditions=args.condition, leave_one_out=args.leave_one_out, neighbours=args.neighbours,
                   estimator=args.estimator, matcher=args.matcher, ransac_px=args.ransac_px,
                   progress=not args.no_progress)

    def load(self) -> LocalizationTask:
        reference = read_reference(self.reference_dir)
        names = sorted(image.name for image in reference.images.values() if image.has_pose)
        queries = self._held_out(reference) if self.leave_one_out else self._given_queries(names)
        conditions = dict(read_condition(spec) for spec in self.condition_specs)
        return LocalizationTask(posed_model(reference), image_items(self.root, names), reference_pairs(reference),
                                queries, conditions)

    def _held_out(self, reference) -> list[Query]:
        neighbours = covisible_neighbours(reference, self.neighbours)
        return [Query(image.name, ImageItem(image.name, self.root / image.name, image.name),
                      reference.camera(image.camera_id), _matrix(image.cam_from_world()),
                      neighbours[image.name], held_out=image.name)
                for image in sorted(reference.images.values(), key=lambda image: image.name) if image.has_pose]

    def _given_queries(self, db_names: list[str]) -> list[Query]:
        cameras = read_queries(self.queries_file)
        retrieved = read_retrieval(self.retrieval_file, db_names)
        truth = read_poses(self.gt_file) if self.gt_file else {}
        queries = []
        for name in [*cameras, *(name for name in retrieved if name not in cameras)]:
            query = Query(name, ImageItem(name, self.root / name, name), cameras.get(name), truth.get(name),
                          retrieved.get(name, []))
            if query.camera is None:
                query.failure = {"kind": "no_intrinsics", "path": str(self.queries_file),
                                 "message": f"{name} is retrieved but has no intrinsics in the query list"}
            elif not query.retrieved:
                query.failure = {"kind": "no_retrieval", "path": str(self.retrieval_file),
                                 "message": f"no reference image is retrieved for {name}"}
            queries.append(query)
        return queries

    def images(self, task: LocalizationTask) -> list[ImageItem]:
        return [*task.db_items, *(query.item for query in task.queries
                                  if query.failure is None and query.held_out is None)]

    def matched_pairs(self, task: LocalizationTask) -> list[tuple[ImageItem, ImageItem]]:
        """The reference pairs the extractor's own points are triangulated from."""
        db = {item.key: item for item in task.db_items}
        return [(db[a], db[b]) for a, b in task.db_pairs if a in db and b in db]

    def evaluate_extractor(self, task: LocalizationTask, source, out: Path) -> tuple[dict, list[dict]]:
        work = cache_folder(out / COLMAP_DIR, source.extractor.name, source.extractor.fingerprint())
        db_features = {}
        for item in task.db_items:
            try:
                db_features[item.key] = source.get(item)
            except InputError:
                continue  # a reference image that cannot be described adds no points; its queries say so
        pairs = [(a, b) for a, b in task.db_pairs if a in db_features and b in db_features]
        matches = {(a, b): self.matcher(db_features[a]["descriptors"], db_features[b]["descriptors"])
                   for a, b in pairs}
        with quiet_colmap():
            write_database(work / DATABASE_FILE, task.reference,
                           {name: colmap_keypoints(f) for name, f in db_features.items()}, matches)
            write_pair_list(work / PAIRS_FILE, pairs)
            verify_matches(work / DATABASE_FILE, work / PAIRS_FILE, VERIFY_PX)
            localizer = Localizer(task.reference, work / DATABASE_FILE, self.root, db_features, matches,
                                  self.matcher, self.ransac_px)
            rows, poses = [], {}
            for query in self._progress(task.queries, source.extractor.name):
                row, pose = localizer.localize(query, source)
                rows.append(row)
                if pose is not None:
                    poses[query.name] = pose
        write_poses(work / POSES_FILE, poses)
        return self.scores(task, rows, work / POSES_FILE), rows

    def _progress(self, queries: list[Query], name: str):
        from tqdm import tqdm

        return tqdm(queries, desc=f"{self.name} {name}", disable=not self.progress)

    def scores(self, task: LocalizationTask, rows: list[dict], poses_file: Path) -> dict:
        """{"queries", "localized", "shares": {condition: {threshold: %}}, medians, "per_query", "poses"}: the
        shares over the queries with a true pose (None where there are none)."""
        known = {query.name for query in task.queries if query.truth is not None}
        scored = [row for row in rows if row["name"] in known]
        groups = {ALL: scored, **{name: [row for row in scored if row["name"] in members]
                                  for name, members in task.conditions.items()}}
        located = [row for row in scored if row["failure"] is None]
        return {"queries": len(rows), "localized": sum(row["failure"] is None for row in rows),
                "scored": len(scored), "shares": {name: shares(group) for name, group in groups.items()},
                "counts": {name: len(group) for name, group in groups.items()},
                "median_position_error": _median(row["position_error"] for row in located),
                "median_rotation_error_deg": _median(row["rotation_error_deg"] for row in located),
                "poses": str(poses_file), "per_query": rows}

    def settings(self) -> dict:
        return {"protocol": "localization", "reference": str(self.reference_dir), "images": str(self.root),
                "mode": "leave_one_out" if self.leave_one_out else "queries",
                "queries": None if self.queries_file is None else str(self.queries_file),
                "retrieval": None if self.retrieval_file is None else str(self.retrieval_file),
                "gt": None if self.gt_file is None else str(self.gt_file), "conditions": self.condition_specs,
                "neighbours": self.neighbours if self.leave_one_out else None,
                "thresholds_m_deg": [list(t) for t in THRESHOLDS]}

    def table(self, results: dict[str, dict]) -> list[dict]:
        rows = []
        for name, result in results.items():
            failed = sum(row["failure"] is not None for row in result["per_query"])
            for condition, values in result["shares"].items():
                rows.append({"extractor": name, "condition": condition,
                             **{key: _dash(value) for key, value in values.items()},
                             "queries": result["counts"][condition], "failed": failed,
                             "median_position_error": _dash(result["median_position_error"]),
                             "median_rotation_error_deg": _dash(result["median_rotation_error_deg"])})
        return rows

    def write_outputs(self, out: Path, results: dict[str, dict]) -> list[Path]:
        from .plots import accuracy_bars_png

        accuracy_bars_png(out / SHARES_PNG, {name: result["shares"][ALL] for name, result in results.items()},
                          "localization: queries within each threshold")
        return [out / SHARES_PNG]


def _matrix(rigid) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :4] = rigid.matrix()
    return pose


def _median(values) -> float | None:
    values = list(values)
    return float(np.median(values)) if values else None


def _dash(value):
    return "-" if value is None else value

