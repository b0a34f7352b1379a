"""Synthetic evaluation data with analytic answers.

- make_pose_scene: a textured surface seen by cameras with known intrinsics and world-to-camera poses, in the
  layout of LoFTR's MegaDepth-1500 test set (Undistorted_SfM/<scene>/images/*.jpg + a scene_info npz with
  image_paths, depth_paths, intrinsics, poses, pair_infos; no depth maps, as in that download). The surface is
  a plane folded once (two planes meeting in a line): a single plane would leave the essential matrix with two
  equally valid solutions. Views are rendered exactly with cv2.warpPerspective through each half's
  plane-induced homography.
- make_colmap_scene: views of the same folded surface from a ring of cameras around the reference one, written
  as images/ and a posed COLMAP model sparse/ (cameras, images, no points) through pycolmap, the ground truth
  of the reconstruction and localization protocols.
- make_hpatches: hpatches-sequences-release folders (i_*/ and v_*/ with 1.ppm..6.ppm and H_1_2..H_1_6) made by
  warping a texture with known homographies; illumination sequences change brightness and contrast only.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

FOLD_SLOPE = 0.6  # surface Z = depth - FOLD_SLOPE |X| in the reference camera: a valley, no self-occlusion


def texture(hw: tuple[int, int], seed: int) -> np.ndarray:
    """(H,W,3) uint8: smoothed noise at several scales plus random filled circles and boxes (blobs and corners
    for every detector)."""
    rng = np.random.default_rng(seed)
    h, w = hw
    image = np.zeros((h, w, 3), np.float32)
    for cell in (4, 12, 40):
        noise = rng.uniform(0, 1, (h // cell + 2, w // cell + 2, 3)).astype(np.float32)
        image += cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC) / 3.0
    image = np.clip(image * 255, 0, 255).astype(np.uint8)
    for _ in range(h * w // 900):
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        size = int(rng.integers(3, 14))
        if rng.uniform() < 0.5:
            cv2.circle(image, (x, y), size, colour, -1, lineType=cv2.LINE_AA)
        else:
            cv2.rectangle(image, (x - size, y - size), (x + size, y + int(rng.integers(2, 14))), colour, -1)
    return image


def look_at(centre: np.ndarray, target: np.ndarray, roll_deg: float = 0.0) -> np.ndarray:
    """World-to-camera (4,4) of an OpenCV camera (x right, y down, z forward) at `centre` looking at `target`,
    world y down like the reference camera's, rolled by `roll_deg` about its optical axis."""
    z = np.asarray(target, np.float64) - centre
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    roll = np.radians(roll_deg)
    R = np.array([[np.cos(roll), -np.sin(roll), 0], [np.sin(roll), np.cos(roll), 0], [0, 0, 1]]) @ R
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = R, -R @ centre
    return pose


def fold_homographies(K_ref: np.ndarray, K: np.ndarray, pose: np.ndarray, depth: float) -> list[np.ndarray]:
    """Pixel homographies from the reference camera (world frame) to a camera with world-to-camera `pose`, for
    the surface's left (X < 0) and right half: H = K (R + t n^T / d) K_ref^-1 for the plane n^T X = d."""
    R, t = pose[:3, :3], pose[:3, 3]
    normals = (np.array([-FOLD_SLOPE, 0.0, 1.0]), np.array([FOLD_SLOPE, 0.0, 1.0]))
    return [K @ (R + np.outer(t, n) / depth) @ np.linalg.inv(K_ref) for n in normals]


def render_view(canvas: np.ndarray, K_ref: np.ndarray, K: np.ndarray, pose: np.ndarray, hw: tuple[int, int],
                depth: float) -> np.ndarray:
    """The folded surface, textured with `canvas` as the reference camera sees it, from camera (K, pose)."""
    h, w = hw
    left = np.zeros(canvas.shape[:2], np.uint8)
    left[:, : round(K_ref[0, 2]) + 1] = 255
    H_left, H_right = fold_homographies(K_ref, K, pose, depth)
    view_left = cv2.warpPerspective(canvas, H_left, (w, h), flags=cv2.INTER_LINEAR)
    view_right = cv2.warpPerspective(canvas, H_right, (w, h), flags=cv2.INTER_LINEAR)
    in_left = cv2.warpPerspective(left, H_left, (w, h), flags=cv2.INTER_NEAREST) > 127
    return np.where(in_left[..., None], view_left, view_right)


def _object_array(items) -> np.ndarray:
    array = np.empty(len(items), dtype=object)
    for k, item in enumerate(items):
        array[k] = item
    return array


def _surface(hw: tuple[int, int], seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K of the views (3, 3), K of the reference camera that sees the whole (2H, 2W) texture, the texture)."""
    h, w = hw
    K = np.array([[0.9 * w, 0, (w - 1) / 2], [0, 0.9 * w, (h - 1) / 2], [0, 0, 1]])
    K_ref = K.copy()
    K_ref[:2, 2] += (w / 2, h / 2)
    return K, K_ref, texture((2 * h, 2 * w), seed)


@dataclass
class PoseScene:
    """What make_pose_scene wrote; paths relative to root. poses[k] is world-to-camera of images[k]."""

    root: Path
    scene_info: str
    images: list[str]
    K: np.ndarray
    poses: list[np.ndarray]
    pairs: list[tuple[int, int]]


def make_pose_scene(root, *, scene: str = "0015", hw: tuple[int, int] = (240, 320), n_views: int = 4,
                    depth: float = 4.0, seed: int = 0) -> PoseScene:
    """Write n_views JPEG views of the folded surface and root/scene_info/<scene>_0.1_0.3.npz (LoFTR layout,
    pairs (0, k) and (k, k+1)). Camera k > 0 sits up to 0.35 depth sideways, looks at the fold's middle and
    rolls a few degrees, so pairs differ by roughly 5-15 degrees of rotation."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    K, K_ref, canvas = _surface(hw, seed)
    target = np.array([0.0, 0.0, depth])
    poses = [np.eye(4)]
    for _ in range(1, n_views):
        offset = rng.uniform(-0.35, 0.35, 3) * depth * np.array([1.0, 0.6, 0.3])
        poses.append(look_at(offset, target + rng.uniform(-0.1, 0.1, 3) * depth, rng.uniform(-4, 4)))
    folder = root / "Undistorted_SfM" / scene / "images"
    folder.mkdir(parents=True, exist_ok=True)
    images = []
    for k, pose in enumerate(poses):
        view = render_view(canvas, K_ref, K, pose, hw, depth)
        image = f"Undistorted_SfM/{scene}/images/view{k:03d}.jpg"
        cv2.imwrite(str(root / image), view[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
        images.append(image)
    pairs = [(0, k) for k in range(1, n_views)] + [(k, k + 1) for k in range(1, n_views - 1)]
    info = Path("scene_info") / f"{scene}_0.1_0.3.npz"
    (root / info).parent.mkdir(parents=True, exist_ok=True)
    np.savez(root / info, image_paths=_object_array(images),
             depth_paths=_object_array([f"phoenix/S6/zl548/MegaDepth_v1/{scene}/dense0/depths/view{k:03d}.h5"
                                        for k in range(n_views)]),
             intrinsics=_object_array([K.copy() for _ in images]), poses=_object_array(poses),
             pair_infos=_object_array([((i, j), 0.5, np.zeros((0, 2), np.float32)) for i, j in pairs]))
    return PoseScene(root=root, scene_info=info.as_posix(), images=images, K=K, poses=poses, pairs=pairs)


@dataclass
class ColmapScene:
    """What make_colmap_scene wrote: root/images/<names>, root/sparse (the posed model); poses[k] is
    world-to-camera (4, 4) of names[k], K (3, 3) their shared intrinsics (pixel centres at integers)."""

    root: Path
    names: list[str]
    K: np.ndarray
    poses: list[np.ndarray]

    @property
    def images(self) -> Path:
        return self.root / "images"

    @property
    def sparse(self) -> Path:
        return self.root / "sparse"


def make_colmap_scene(root, *, n_views: int = 6, hw: tuple[int, int] = (240, 320), depth: float = 4.0,
                      radius: float = 0.3, seed: int = 0) -> ColmapScene:
    """Write n_views JPEG views of the folded surface: the reference camera, then cameras on an ellipse of
    `radius` x depth around it, each looking at the fold's middle (rolled a few degrees), and the posed model
    (one PINHOLE camera, COLMAP's principal point = K's + 0.5) under root/sparse."""
    import pycolmap

    root = Path(root)
    rng = np.random.default_rng(seed)
    h, w = hw
    K, K_ref, canvas = _surface(hw, seed)
    target = np.array([0.0, 0.0, depth])
    poses = [np.eye(4)]
    for k in range(1, n_views):
        angle = 2 * np.pi * k / (n_views - 1)
        centre = radius * depth * np.array([np.cos(angle), 0.7 * np.sin(angle), 0.3 * np.sin(2 * angle)])
        poses.append(look_at(centre, target + rng.uniform(-0.05, 0.05, 3) * depth, rng.uniform(-4, 4)))
    model = pycolmap.Reconstruction()
    model.add_camera_with_trivial_rig(pycolmap.Camera(model="PINHOLE", width=w, height=h, camera_id=1,
                                                      params=[K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5]))
    (root / "images").mkdir(parents=True, exist_ok=True)
    names = []
    for k, pose in enumerate(poses):
        name = f"view{k:03d}.jpg"
        view = render_view(canvas, K_ref, K, pose, hw, depth)
        cv2.imwrite(str(root / "images" / name), view[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
        model.add_image_with_trivial_frame(pycolmap.Image(name=name, camera_id=1, image_id=k + 1),
                                           pycolmap.Rigid3d(pose[:3, :4]))
        names.append(name)
    (root / "sparse").mkdir(exist_ok=True)
    model.write(str(root / "sparse"))
    return ColmapScene(root=root, names=names, K=K, poses=poses)


def random_homography(rng: np.random.Generator, hw: tuple[int, int], strength: float) -> np.ndarray:
    """A homography moving each image corner by up to `strength` x the image size."""
    h, w = hw
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float32)
    shift = rng.uniform(-strength, strength, (4, 2)) * np.array([w, h])
    moved = (corners + shift).astype(np.float32)
    return cv2.getPerspectiveTransform(corners, moved).astype(np.float64)


def make_hpatches(root, names=("i_lamp", "i_wall", "v_bird", "v_yard"), *, hw: tuple[int, int] = (180, 240),
                  seed: int = 0) -> list[str]:
    """Write one HPatches sequence per name under root: 1.ppm (a texture), k.ppm = 1.ppm warped by H_1_k
    (k = 2..6, whitespace-separated text). v_* warp with perspective (corners move up to 12 %); i_* keep the
    geometry (H = identity) and change gain and offset. Returns the sequence folders' names."""
    root = Path(root)
    for index, name in enumerate(names):
        rng = np.random.default_rng([seed, index])
        folder = root / name
        folder.mkdir(parents=True, exist_ok=True)
        base = texture(hw, seed * 1000 + index)
        cv2.imwrite(str(folder / "1.ppm"), base[..., ::-1])
        for k in range(2, 7):
            if name.startswith("v_"):
                H = random_homography(rng, hw, 0.12)
                image = cv2.warpPerspective(base, H, (hw[1], hw[0]), flags=cv2.INTER_LINEAR)
            else:
                H = np.eye(3)
                image = np.clip(base * rng.uniform(0.5, 1.3) + rng.uniform(-30, 30), 0, 255).astype(np.uint8)
            cv2.imwrite(str(folder / f"{k}.ppm"), image[..., ::-1])
            np.savetxt(folder / f"H_1_{k}", H, fmt="%.10g", delimiter="  ")
    return list(names)
