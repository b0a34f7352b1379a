"""One query's pose against a re-triangulated reference: its matches to the retrieved reference images' keypoints
that carry a 3D point become 2D-3D correspondences for pycolmap.estimate_and_refine_absolute_pose. The reference
is triangulated once, or once per held-out image in leave-one-out (so a query never sees points it helped make)."""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from ..errors import InputError
from .colmap_db import RANSAC_SEED, colmap_keypoints
from .colmap_models import rotation_error_deg
from .feature_layout import grids

MIN_CORRESPONDENCES = 4  # a P3P sample and one to check it


class Localizer:
    """Localises queries (localization.Query) against `reference` (posed, no points) whose images' keypoints and
    verified matches are in `database`; `db_matches` ((name0, name1) -> (K, 2)) are the raw matches written
    there, reused for a held-out query (its matches to the other reference images are the same)."""

    def __init__(self, reference, database: Path, root: Path, db_features: dict, db_matches: dict, matcher,
                 ransac_px: float):
        self.reference, self.database, self.root = reference, database, root
        self.db_features, self.db_matches = db_features, db_matches
        self.matcher, self.ransac_px = matcher, ransac_px
        self.fold, self.model, self.point_ids = (), None, {}

    def triangulated(self, held_out: str | None):
        """The reference triangulated without `held_out` (None: with every image); the last one is kept."""
        import pycolmap

        if self.fold != (held_out,):
            fold = pycolmap.Reconstruction(self.reference)
            if held_out is not None:
                fold.deregister_frame(fold.find_image_with_name(held_out).frame_id)
            with tempfile.TemporaryDirectory() as scratch:
                self.model = pycolmap.triangulate_points(fold, str(self.database), str(self.root), scratch)
            self.fold, self.point_ids = (held_out,), {}
        return self.model

    def _point_ids(self, name: str) -> np.ndarray:
        """(N,) 3D point id of each keypoint of reference image `name` in the current model, -1 where none."""
        if name not in self.point_ids:
            image = self.model.find_image_with_name(name)
            ids = np.full(len(self.db_features[name]["keypoints"]), -1, np.int64)
            if image is not None:
                for index in image.get_observation_point2D_idxs():
                    ids[index] = image.points2D[index].point3D_id
            self.point_ids[name] = ids
        return self.point_ids[name]

    def _matches(self, query, features: dict, name: str) -> np.ndarray:
        """(K, 2) matches of the query's keypoints (column 0) to reference image `name`'s."""
        if (query.held_out, name) in self.db_matches:
            return self.db_matches[query.held_out, name]
        if (name, query.held_out) in self.db_matches:
            return self.db_matches[name, query.held_out][:, ::-1]
        return self.matcher(features["descriptors"], self.db_features[name]["descriptors"])

    def correspondences(self, query, features: dict) -> tuple[np.ndarray, np.ndarray, int]:
        """(points2D (M, 2) COLMAP pixels, points3D (M, 3), matches) of the query against its retrieved images,
        each (query keypoint, 3D point) once."""
        model = self.triangulated(query.held_out)
        keypoints, found, matched = colmap_keypoints(features), set(), 0
        for name in query.retrieved:
            if name == query.held_out or name not in self.db_features:
                continue
            matches = self._matches(query, features, name)
            matched += len(matches)
            ids = self._point_ids(name)[matches[:, 1]]
            found.update((int(i), int(p)) for i, p in zip(matches[:, 0], ids) if p >= 0)
        found = sorted(found)
        points2D = np.array([keypoints[i] for i, _ in found], np.float64).reshape(-1, 2)
        points3D = np.array([model.point3D(p).xyz for _, p in found], np.float64).reshape(-1, 3)
        return points2D, points3D, matched

    def localize(self, query, source) -> tuple[dict, object | None]:
        """(the query's row, its pycolmap.Rigid3d cam_from_world or None)."""
        import pycolmap

        row = {"name": query.name, "matches": 0, "correspondences": 0, "inliers": 0, "position_error": None,
               "rotation_error_deg": None, "failure": query.failure}
        if query.failure is not None:
            return row, None
        try:
            features = self.db_features.get(query.held_out) if query.held_out else source.get(query.item)
            if features is None:
                raise InputError("the held-out image could not be described", path=query.item.path,
                                 kind="missing_image")
        except InputError as err:
            return {**row, "failure": err.to_record()}, None
        (height, width), camera = grids(features)[0], query.camera
        if (camera.width, camera.height) != (width, height):
            return {**row, "failure": {"kind": "bad_intrinsics", "message": f"{query.name}: the camera is "
                                       f"{camera.width}x{camera.height}, the image {width}x{height}"}}, None
        points2D, points3D, matched = self.correspondences(query, features)
        row.update(matches=matched, correspondences=len(points2D))
        estimate = None
        if len(points2D) >= MIN_CORRESPONDENCES:
            options = pycolmap.AbsolutePoseEstimationOptions()
            options.ransac.max_error = self.ransac_px
            options.ransac.random_seed = RANSAC_SEED
            estimate = pycolmap.estimate_and_refine_absolute_pose(points2D, points3D, camera, options)
        if estimate is None:
            kind = "too_few_matches" if len(points2D) < MIN_CORRESPONDENCES else "no_pose_found"
            return {**row, "failure": {"kind": kind, "message": f"{query.name}: {len(points2D)} 2D-3D "
                                                                f"correspondences"}}, None
        pose = estimate["cam_from_world"]
        row["inliers"] = int(estimate["num_inliers"])
        if query.truth is not None:
            row["position_error"], row["rotation_error_deg"] = pose_errors(query.truth, pose)
        return row, pose


def pose_errors(truth: np.ndarray, estimate) -> tuple[float, float]:
    """(camera centre distance, rotation angle in degrees) of a pycolmap.Rigid3d world-to-camera against the
    true (4, 4)."""
    R, t = estimate.rotation.matrix(), np.asarray(estimate.translation)
    centre, true_centre = -R.T @ t, -truth[:3, :3].T @ truth[:3, 3]
    return float(np.linalg.norm(centre - true_centre)), rotation_error_deg(R, truth[:3, :3])
