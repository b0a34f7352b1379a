"""A COLMAP reconstruction without dense depth (sparse points only), of make_pose_scene's views (needs pycolmap).

make_sparse_scene writes make_pose_scene's rendered views and, in root/sparse, the model COLMAP's sparse
reconstruction of them would hold: one PINHOLE camera with the views' K, each view's world-to-camera pose, and
3D points on the folded surface, each observed (exact projection) by every view that sees it inside the image.
No stereo/ folder: a model without MVS depth, as `colmap mapper` + `image_undistorter` give on a machine
without CUDA.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .eval_scenes import FOLD_SLOPE, PoseScene, make_pose_scene


@dataclass
class SparseScene:
    """root: the data root; images: the image folder relative to it; sparse: the model folder relative to
    it; points: 3D point id -> xyz (world); scene: the pose scene the views come from."""

    root: Path
    images: str
    sparse: str
    points: dict[int, np.ndarray]
    scene: PoseScene


def surface_points(rng: np.random.Generator, count: int, depth: float) -> np.ndarray:
    """(count, 3) points of make_pose_scene's folded surface Z = depth - FOLD_SLOPE |X| (world frame)."""
    x = rng.uniform(-0.45, 0.45, count) * depth
    y = rng.uniform(-0.3, 0.3, count) * depth
    return np.column_stack([x, y, depth - FOLD_SLOPE * np.abs(x)])


def make_sparse_scene(root, *, n_views: int = 4, hw: tuple[int, int] = (120, 160), n_points: int = 200,
                      depth: float = 4.0, seed: int = 0) -> SparseScene:
    """Write the views (root/Undistorted_SfM/0015/images/view00k.jpg) and their model (root/sparse, binary)."""
    import pycolmap

    root = Path(root)
    scene = make_pose_scene(root, hw=hw, n_views=n_views, depth=depth, seed=seed)
    h, w = hw
    K = scene.K
    model = pycolmap.Reconstruction()
    model.add_camera_with_trivial_rig(pycolmap.Camera(model="PINHOLE", width=w, height=h, camera_id=1,
                                                      params=[K[0, 0], K[1, 1], K[0, 2], K[1, 2]]))
    xyz = surface_points(np.random.default_rng(seed), n_points, depth)
    tracks: dict[int, list[tuple[int, int]]] = {}
    for image_id, (image, pose) in enumerate(zip(scene.images, scene.poses), start=1):
        cam = xyz @ pose[:3, :3].T + pose[:3, 3]
        uv = cam[:, :2] / cam[:, 2:] * K[[0, 1], [0, 1]] + K[:2, 2]
        seen = np.flatnonzero((cam[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h))
        points2D = pycolmap.Point2DList([pycolmap.Point2D(uv[k]) for k in seen])
        colmap_image = pycolmap.Image(name=Path(image).name, points2D=points2D, camera_id=1, image_id=image_id)
        model.add_image_with_trivial_frame(colmap_image, pycolmap.Rigid3d(pycolmap.Rotation3d(pose[:3, :3]),
                                                                          pose[:3, 3].copy()))
        for index, point in enumerate(seen.tolist()):
            tracks.setdefault(point + 1, []).append((image_id, index))
    points = {}
    for point_id, elements in sorted(tracks.items()):
        track = pycolmap.Track()
        for image_id, index in elements:
            track.add_element(image_id, index)
        points[point_id] = xyz[point_id - 1]
        model.add_point3D_with_id(point_id, pycolmap.Point3D(xyz=xyz[point_id - 1], track=track))
    (root / "sparse").mkdir(parents=True, exist_ok=True)
    model.write(str(root / "sparse"))
    return SparseScene(root=root, images=str(Path(scene.images[0]).parent), sparse="sparse", points=points,
                       scene=scene)
