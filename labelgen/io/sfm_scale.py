"""The check a COLMAP model gives MoGe-2's metric depth: the scale between MoGe's depth and the model's.

For each image of a run whose depth MoGe-2 gives (teachers.depth, or an image without a depth map), the 3D
points of its COLMAP model that the image sees have a depth in that camera (the model's units); MoGe's depth
map has one at the pixel each point was observed in. The median over those points of MoGe's depth / the
point's depth is the scale a user trusts when taking MoGe's depth for that image (1 for a metric model; for a
model of arbitrary scale, the same for every image of one model when MoGe is consistent).
"""
from __future__ import annotations

import logging
from collections import defaultdict
from pathlib import Path

import numpy as np

from ..errors import LabelgenError

log = logging.getLogger("labelgen.io")


def observed_points(tables, k: int) -> np.ndarray:
    """float32 (N, 3): u, v (COLMAP's pixel coordinates: the top-left pixel's centre at (0.5, 0.5)) and depth
    in the camera of each 2D point of image k of `tables` (colmap_files.ModelTables, checked) with a 3D point
    in front of the camera."""
    from .colmap_files import INVALID_POINT3D

    observed = tables.observations[k]
    seen = observed != INVALID_POINT3D
    order = np.argsort(tables.point_ids)
    rows = order[np.searchsorted(tables.point_ids[order], observed[seen])]  # every id is a point's (checked)
    R, t = tables.cam_from_world[k][:, :3], tables.cam_from_world[k][:, 3]
    z = tables.point_xyz[rows] @ R[2] + t[2]
    keep = z > 0
    return np.column_stack([tables.observation_xy[k][seen][keep], z[keep]]).astype(np.float32)


def model_points(root, records: list[dict]) -> dict[str, np.ndarray]:
    """sample name -> observed_points of its image, for the manifest lines (dicts) whose source names a COLMAP
    model ({"colmap": model folder relative to root, "image_id": id}); each model is read once, with
    load_model's checks (colmap.load_tables). Samples of other sources are left out, and so (with a warning:
    the check is the report's, the labels do not need it) those of a model that cannot be read or lacks their
    image."""
    from .colmap import load_tables

    by_model: dict[str, list[dict]] = defaultdict(list)
    for record in records:
        source = record.get("source") or {}
        if isinstance(source.get("colmap"), str) and isinstance(source.get("image_id"), int):
            by_model[source["colmap"]].append(record)
    points = {}
    for folder, members in by_model.items():
        try:
            tables = load_tables(Path(root) / folder)
        except LabelgenError as err:
            log.warning("no depth scale check for the %d sample(s) of the COLMAP model %s: %s", len(members),
                        folder, err)
            continue
        images = {image_id: k for k, image_id in enumerate(tables.image_ids)}
        lacking = [record["name"] for record in members if record["source"]["image_id"] not in images]
        if lacking:
            log.warning("no depth scale check for %d sample(s), first %s: the COLMAP model %s lacks their image "
                        "id (re-index it)", len(lacking), lacking[0], folder)
        for record in members:
            if record["name"] not in lacking:
                points[record["name"]] = observed_points(tables, images[record["source"]["image_id"]])
    return points


def depth_scale(depth: np.ndarray, points: np.ndarray) -> dict | None:
    """{"ratio": median of depth / point depth, "q25", "q75": its quartiles, "points": how many} over the
    points (N, 3) (observed_points) that fall in a pixel of `depth` (H, W), float, 0 = invalid, with valid
    depth; None when none does. A point's pixel is the one holding (u, v): row floor(v), column floor(u)."""
    rows, cols = np.floor(points[:, 1]).astype(np.int64), np.floor(points[:, 0]).astype(np.int64)
    inside = (rows >= 0) & (rows < depth.shape[0]) & (cols >= 0) & (cols < depth.shape[1])
    measured = np.zeros(len(points), np.float64)
    measured[inside] = depth[rows[inside], cols[inside]]
    valid = inside & np.isfinite(measured) & (measured > 0)
    if not valid.any():
        return None
    ratios = measured[valid] / points[valid, 2].astype(np.float64)
    q25, median, q75 = np.percentile(ratios, [25, 50, 75])
    return {"ratio": float(median), "q25": float(q25), "q75": float(q75), "points": int(valid.sum())}


def scale_summary(per_image: dict[str, dict]) -> dict | None:
    """The run report's depth_scale: per image (name -> depth_scale) and, over the images, the median, the
    smallest and the largest ratio; None without any image."""
    if not per_image:
        return None
    ratios = np.array([entry["ratio"] for entry in per_image.values()])
    return {"images": len(per_image), "median": float(np.median(ratios)), "min": float(ratios.min()),
            "max": float(ratios.max()), "per_image": dict(sorted(per_image.items()))}


def scale_line(summary: dict) -> str:
    """The report's one line on depth_scale."""
    return (f"MoGe-2's depth / the COLMAP points' depth: median {summary['median']:.3g} over {summary['images']} "
            f"image(s), per image {summary['min']:.3g} to {summary['max']:.3g}")
