"""Sparse 3D reconstruction (the COLMAP protocol of Schönberger et al. 2017, as PoSFeat and SAMFeat report it):
every image described, matched over a pair list, written as a COLMAP database, verified by COLMAP's two-view
geometry and reconstructed by pycolmap.incremental_mapping, or triangulated against a reference model's poses
(the ETH3D protocol). Reports registered images, points, observations, mean track length, mean reprojection
error and, against a reference, the registered images' pose error after a similarity alignment."""
from __future__ import annotations

import argparse
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..errors import ConfigError, InputError
from ..io.indexing import IMAGE_SUFFIXES
from .colmap_db import (
    DATABASE_FILE,
    PAIRS_FILE,
    RANSAC_SEED,
    VERIFY_PX,
    colmap_keypoints,
    exhaustive_pairs,
    inlier_counts,
    quiet_colmap,
    read_pair_list,
    verify_matches,
    write_database,
    write_pair_list,
)
from .colmap_models import (
    MIN_IMAGES,
    aligned_pose_errors,
    image_items,
    posed_model,
    read_reference,
    scene_scale,
    unposed_model,
)
from .features import cache_folder
from .images import ImageItem
from .protocol import Protocol

COLMAP_DIR, MODEL_DIR = "colmap", "sparse"
FOLDER_SUFFIXES = (*IMAGE_SUFFIXES, ".ppm")
ALIGN_SHARE = 0.1  # similarity RANSAC threshold: this share of the reference's camera spread
TRACKS_PNG = "track_length.png"


@dataclass
class ReconstructionTask:
    """The images (`items`, ordered by name), the pairs to match, the model a database starts from (cameras,
    and with a reference its poses) and the reference (None without). `failures`: image name -> record."""

    items: list[ImageItem]
    pairs: list[tuple[str, str]]
    start: object
    reference: object = None
    failures: dict[str, dict] = field(default_factory=dict)


def folder_images(root: Path) -> list[str]:
    """Image files under `root` (any depth), as sorted POSIX paths relative to it."""
    if not Path(root).is_dir():
        raise InputError("image folder not found", path=root, kind="missing_input",
                         hint="--images takes the folder the images (or the model's image names) are under")
    return sorted(p.relative_to(root).as_posix() for p in Path(root).rglob("*")
                  if p.is_file() and p.suffix.lower() in FOLDER_SUFFIXES)


def image_sizes(items: list[ImageItem]) -> tuple[dict[str, tuple[int, int]], dict[str, dict]]:
    """(name -> (W, H) of every readable image, name -> failure record of the others)."""
    from .feature_files import native_hw

    sizes, failures = {}, {}
    for item in items:
        try:
            height, width = native_hw(item.path)
        except InputError as err:
            failures[item.key] = err.to_record()
            continue
        sizes[item.key] = (width, height)
    return sizes, failures


class ReconstructionProtocol(Protocol):
    """COLMAP reconstruction statistics of every extractor's features on one image set."""

    name = "reconstruction"
    unit = "image"
    summary = "sparse 3D reconstruction with COLMAP (registered images, points, track length)"
    description = """\
Sparse reconstruction (COLMAP protocol): the images of --images (or those of --reference MODEL, with its
intrinsics) are described, matched over --pairs (hloc's `name0 name1` list; default every pair), written as a
COLMAP database (OUT/colmap/<extractor>/database.db) through pycolmap, verified by COLMAP's two-view geometry
(RANSAC at --ransac-px, default 4) and reconstructed by pycolmap.incremental_mapping, or with --triangulate
triangulated at --reference's poses. Reports registered images, 3D points, observations, mean track length, mean
reprojection error and, with --reference, the rotation and camera-centre errors of the registered images after
a similarity alignment. Writes OUT/results.json, OUT/track_length.png and the model OUT/colmap/<extractor>/sparse
(open it in COLMAP)."""
    columns = (("extractor", "extractor"), ("images", "images"), ("registered", "registered"),
               ("points", "points"), ("observations", "observations"), ("mean_track_length", "track length"),
               ("mean_reprojection_error_px", "reproj px"), ("median_rotation_error_deg", "rot err deg"),
               ("max_rotation_error_deg", "max rot deg"))
    estimators = ("colmap",)
    default_px: ClassVar[dict[str, float]] = {"colmap": VERIFY_PX}

    def __init__(self, images: Path, reference: Path | None = None, pairs_file: Path | None = None,
                 triangulate: bool = False, single_camera: bool = False, **common):
        super().__init__(**common)
        if triangulate and reference is None:
            raise ConfigError("--triangulate keeps the poses of a reference model: pass --reference MODEL")
        self.root, self.reference = Path(images), reference
        self.pairs_file, self.triangulate, self.single_camera = pairs_file, triangulate, single_camera

    @staticmethod
    def add_arguments(parser) -> None:
        parser.add_argument("--images", required=True, type=Path,
                            help="folder of the images (every image under it, or --reference's image names)")
        parser.add_argument("--reference", type=Path, metavar="MODEL",
                            help="COLMAP model: its images, intrinsics, and the poses errors are measured against")
        parser.add_argument("--triangulate", action="store_true",
                            help="keep --reference's poses and only triangulate (ETH3D protocol)")
        parser.add_argument("--pairs", type=Path, help="hloc pair list `name0 name1` (default: every pair)")
        parser.add_argument("--single-camera", action="store_true",
                            help="without --reference: one shared camera per image size (default one per image)")
        parser.add_argument("--ransac-px", type=float,
                            help="two-view verification RANSAC threshold, px (default 4, COLMAP's)")

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ReconstructionProtocol:
        return cls(args.images, args.reference, args.pairs, args.triangulate, args.single_camera,
                   estimator=args.estimator, matcher=args.matcher, ransac_px=args.ransac_px,
                   progress=not args.no_progress)

    def load(self) -> ReconstructionTask:
        if self.reference is not None:
            reference = read_reference(self.reference)
            names = sorted(image.name for image in reference.images.values() if image.has_pose)
            items = image_items(self.root, names)
            start, failures = posed_model(reference), {}
        else:
            reference, names = None, folder_images(self.root)
            items = image_items(self.root, names)
            sizes, failures = image_sizes(items)
            start = unposed_model(sizes, self.single_camera)
        if len(names) < MIN_IMAGES:
            raise InputError(f"{len(names)} image(s): a reconstruction needs at least {MIN_IMAGES}",
                             path=self.reference or self.root, kind="too_few_images")
        pairs = read_pair_list(self.pairs_file, names) if self.pairs_file else exhaustive_pairs(names)
        return ReconstructionTask(items, pairs, start, reference, failures)

    def images(self, task: ReconstructionTask) -> list[ImageItem]:
        return [item for item in task.items if item.key not in task.failures]

    def matched_pairs(self, task: ReconstructionTask) -> list[tuple[ImageItem, ImageItem]]:
        described = {item.key: item for item in self.images(task)}
        return [(described[a], described[b]) for a, b in task.pairs if a in described and b in described]

    def evaluate_extractor(self, task: ReconstructionTask, source, out: Path) -> tuple[dict, list[dict]]:
        work = cache_folder(out / COLMAP_DIR, source.extractor.name, source.extractor.fingerprint())
        failures, features = dict(task.failures), {}
        for item in self.images(task):
            try:
                features[item.key] = source.get(item)
            except InputError as err:
                failures[item.key] = err.to_record()
        described = [(a, b) for a, b in task.pairs if a in features and b in features]
        matches = {(a, b): self.matcher(features[a]["descriptors"], features[b]["descriptors"])
                   for a, b in described}
        with quiet_colmap():
            ids = write_database(work / DATABASE_FILE, task.start,
                                 {name: colmap_keypoints(f) for name, f in features.items()}, matches)
            write_pair_list(work / PAIRS_FILE, described)
            verify_matches(work / DATABASE_FILE, work / PAIRS_FILE, self.ransac_px)
            inliers = inlier_counts(work / DATABASE_FILE, ids, described)
            model = self.reconstruct(task, work)
        per_pair = [{"name0": a, "name1": b, "matches": len(matches[(a, b)]), "inliers": n}
                    for (a, b), n in zip(described, inliers)]
        return self.statistics(task, model, work, failures, per_pair)

    def reconstruct(self, task: ReconstructionTask, work: Path):
        """The model COLMAP makes from the verified database (the largest, when mapping gives several), written
        to work/sparse; None when it registers nothing."""
        import pycolmap

        target = work / MODEL_DIR
        shutil.rmtree(target, ignore_errors=True)
        target.mkdir(parents=True)
        options = pycolmap.IncrementalPipelineOptions()
        options.random_seed = RANSAC_SEED
        if self.triangulate:
            return pycolmap.triangulate_points(task.start, str(work / DATABASE_FILE), str(self.root), str(target),
                                               options=options)
        if task.reference is not None:  # the reference's intrinsics are given, not estimated
            options.ba_refine_focal_length = options.ba_refine_extra_params = False
        with tempfile.TemporaryDirectory(dir=work) as scratch:
            models = pycolmap.incremental_mapping(str(work / DATABASE_FILE), str(self.root), scratch, options)
        if not models:
            return None
        model = max(models.values(), key=lambda m: (m.num_reg_images(), m.num_points3D()))
        model.write(str(target))
        return model

    def statistics(self, task: ReconstructionTask, model, work: Path, failures: dict,
                   per_pair: list[dict]) -> tuple[dict, list[dict]]:
        """(results, per-image rows) of one extractor's model."""
        registered = {} if model is None else {image.name: image for image in model.images.values()
                                               if image.has_pose}
        errors = None
        if model is not None and task.reference is not None and not self.triangulate:
            errors = aligned_pose_errors(model, task.reference, ALIGN_SHARE * scene_scale(task.reference))
        rows = []
        for item in task.items:
            image = registered.get(item.key)
            error = (errors or {}).get(item.key)
            failure = failures.get(item.key) or (None if image is not None else {
                "kind": "not_registered", "message": f"{item.key}: COLMAP did not register the image"})
            rows.append({"name": item.key, "registered": image is not None,
                         "observations": 0 if image is None else image.num_points3D,
                         "rotation_error_deg": None if error is None else error.rotation_deg,
                         "centre_error": None if error is None else error.centre, "failure": failure})
        tracks = [] if model is None else [point.track.length() for point in model.points3D.values()]
        rotation = [row["rotation_error_deg"] for row in rows if row["rotation_error_deg"] is not None]
        centre = [row["centre_error"] for row in rows if row["centre_error"] is not None]
        results = {
            "images": len(task.items), "registered": len(registered), "points": len(tracks),
            "observations": int(np.sum(tracks)) if tracks else 0,
            "mean_track_length": float(np.mean(tracks)) if tracks else 0.0,
            "mean_reprojection_error_px": None if model is None else float(model.compute_mean_reprojection_error()),
            "median_rotation_error_deg": float(np.median(rotation)) if rotation else None,
            "max_rotation_error_deg": float(np.max(rotation)) if rotation else None,
            "median_centre_error": float(np.median(centre)) if centre else None,
            "max_centre_error": float(np.max(centre)) if centre else None,
            "track_lengths": {int(k): int(n) for k, n in zip(*np.unique(tracks, return_counts=True))},
            "model": None if model is None else str(work / MODEL_DIR), "database": str(work / DATABASE_FILE),
            "per_image": rows, "per_pair": per_pair}
        return results, rows

    def settings(self) -> dict:
        return {"protocol": "reconstruction", "images": str(self.root),
                "reference": None if self.reference is None else str(self.reference),
                "mode": "triangulation" if self.triangulate else "incremental_mapping",
                "pairs_file": None if self.pairs_file is None else str(self.pairs_file),
                "single_camera": self.single_camera}

    def table(self, results: dict[str, dict]) -> list[dict]:
        return [{"extractor": name, **{key: "-" if result[key] is None else result[key]
                                       for key, _ in self.columns[1:]}} for name, result in results.items()]

    def write_outputs(self, out: Path, results: dict[str, dict]) -> list[Path]:
        from .plots import track_length_png

        track_length_png(out / TRACKS_PNG, {name: result["track_lengths"] for name, result in results.items()})
        return [out / TRACKS_PNG]
