"""A tiny synthetic dataset in the real layouts: MegaDepth v1 tree, LoFTR-style scene_info, MoGe-2 folders,
COCO-panoptic segmentations. Depth, normals and segments are rendered analytically from boxes (ground slabs,
a building, a tree, a person) seen by pinhole cameras that look at the building's corner, so pairs overlap.
Textures are band-limited by each pixel's footprint, as a camera's pixels average: point-sampled, they aliased
differently in each view, which made matches imprecise or wrong.

World frame: y up. Cameras: OpenCV frame (x right, y down, z forward), poses world-to-camera.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import h5py
import numpy as np

import labelgen.io  # noqa: F401  (sets OPENCV_IO_ENABLE_OPENEXR before cv2 writes EXR)
from labelgen.io.exr import write_exr
from labelgen.io.moge import K_to_fov, encode_moge_normal_png

MEGADEPTH_DIR = "phoenix/S6/zl548/MegaDepth_v1"
SCENE_INFO_DIR = "scene_info_0.1_0.7"
SKY = "sky-other-merged"
# COCO-panoptic category ids and "isthing" of the names the scene uses
COCO_CATEGORIES = {"person": (1, 1), "road": (149, 0), "tree-merged": (184, 0), SKY: (187, 0),
                   "pavement-merged": (191, 0), "building-other-merged": (197, 0)}
BASE_COLOURS = {"pavement-merged": (150, 140, 125), "road": (90, 90, 95), "building-other-merged": (190, 120, 90),
                "tree-merged": (60, 130, 50), "person": (200, 60, 70)}
# smooth noise on top of the hashed cells, (lattice spacing in cells, weight): structure from about 2 to 20 px at
# the demo's distances, so that detectors find repeatable corners and blobs on every surface
NOISE_OCTAVES = ((2.0, 1.0), (0.7, 1.0), (0.25, 0.8))
CONTRAST = 2.5
# cameras: 11 m from the building's front-right corner (2 m up), looking 35 degrees off the front wall's normal
# and down from 4 m (more of the ground seen less obliquely), on a ring of these radii (sideways, up) in metres
VIEW_AZIMUTH_DEG, VIEW_DISTANCE, CAMERA_HEIGHT, RING_RADII = 35.0, 11.0, 4.0, (2.0, 1.2)
CELL_SIZES = {"pavement-merged": 0.5, "road": 0.4, "building-other-merged": 0.3, "tree-merged": 0.15,
              "person": 0.1}


@dataclass
class Box:
    """Axis-aligned box in world coordinates, lo and hi (3,)."""

    lo: np.ndarray
    hi: np.ndarray
    category: str


@dataclass
class DemoImage:
    """One rendered view; paths relative to the dataset root."""

    name: str
    scene: str
    stem: str
    image: str
    depth: str
    moge: str
    segmentation: str
    K: np.ndarray
    pose: np.ndarray


@dataclass
class DemoDataset:
    """What make_demo_dataset wrote. scene_infos / segmentation_json: scene -> path relative to root."""

    root: Path
    images: list[DemoImage]
    scene_infos: dict[str, str]
    segmentation_json: dict[str, str]
    pairs: list[tuple[str, str, float]] = field(default_factory=list)


def _scene_boxes(rng: np.random.Generator) -> list[Box]:
    jitter = rng.uniform(-0.5, 0.5, size=4)
    boxes = [((-25, -1, -10), (-1.2, 0, 40), "pavement-merged"), ((-1.2, -1, -10), (1.2, 0, 40), "road"),
             ((1.2, -1, -10), (25, 0, 40), "pavement-merged"),
             ((-4 + jitter[0], 0, 9), (3 + jitter[0], 5 + jitter[1], 15), "building-other-merged"),
             ((0.0 + jitter[2], 0, 5.5), (0.8 + jitter[2], 3.5, 6.5), "tree-merged"),
             ((4.5 + jitter[3], 0, 5), (5.0 + jitter[3], 1.8, 5.4), "person")]
    return [Box(np.array(lo, float), np.array(hi, float), category) for lo, hi, category in boxes]


def _look_at(centre: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World-to-camera (4, 4) for an OpenCV camera at `centre` looking at `target`, world y up."""
    z = target - centre
    z /= np.linalg.norm(z)
    y = np.array([0.0, -1.0, 0.0])
    y -= z * (y @ z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    R = np.stack([x, y, z])
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = R, -R @ centre
    return pose


def _cameras(rng, n_images: int, size: tuple[int, int]):
    """K (3, 3) and n_images world-to-camera poses (4, 4) on a ring across one line of sight to the building's
    front-right corner. Seen obliquely, the corner shows two walls at right angles: with one wall in view, most
    matches lie on one plane, whose essential matrix is ambiguous (ORB's translation errors reach 80-90 degrees).
    On a ring no pair is much shorter than the rest: with 6 views, baselines are 0.10 to 0.34 of the distance
    (on a line they were 0.05 to 0.29, and the nearest pairs saw too little parallax)."""
    H, W = size
    focal = 0.9 * W
    K = np.array([[focal, 0.0, W / 2.0], [0.0, focal, H / 2.0], [0.0, 0.0, 1.0]])
    azimuth = np.radians(VIEW_AZIMUTH_DEG)
    forward = np.array([-np.sin(azimuth), 0.0, np.cos(azimuth)])
    sideways = np.array([np.cos(azimuth), 0.0, np.sin(azimuth)])
    corner = np.array([3.0, 2.0, 9.0])
    poses = []
    for angle in 2 * np.pi * np.arange(n_images) / n_images:
        centre = (corner - VIEW_DISTANCE * forward + RING_RADII[0] * np.cos(angle) * sideways
                  + np.array([0.0, CAMERA_HEIGHT - corner[1] + RING_RADII[1] * np.sin(angle), 0.0])
                  + rng.uniform(-0.2, 0.2, 3))
        poses.append(_look_at(centre, corner + rng.uniform(-0.5, 0.5, 3)))
    return K, poses


def _mix(h: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser: every input bit flips about half the output bits (uint64 arrays)."""
    h = (h ^ (h >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    h = (h ^ (h >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return h ^ (h >> np.uint64(31))


def _hash_unit(*ints: np.ndarray) -> np.ndarray:
    """Deterministic pseudo-random values in [0, 1) from integer arrays (vectorised integer hash). Neighbouring
    inputs give unrelated values (a weaker mix left a checkerboard, which no matcher can tell apart)."""
    h = np.zeros(np.broadcast(*ints).shape, np.uint64)
    with np.errstate(over="ignore"):  # wrap-around multiplication is the point of the hash
        for k, value in enumerate(ints):
            key = np.asarray(value).astype(np.int64).astype(np.uint64)
            h = _mix(h ^ (key + np.uint64(0x9E3779B97F4A7C15) * np.uint64(k + 1)))
    return (h >> np.uint64(40)).astype(np.float64) / float(1 << 24)


def _face_axes(face_axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two world axes spanning a face, (H, W) each, from its normal's axis (H, W)."""
    return np.where(face_axis == 0, 1, 0), np.where(face_axis == 2, 1, 2)


def _lattice_noise(coords: np.ndarray, ramp: np.ndarray | None, box_index: np.ndarray, face_axis: np.ndarray,
                   key: int) -> np.ndarray:
    """Noise in [0, 1) (H, W) on each face: values hashed with `key` at the integer points of the face's
    coordinates `coords` (H, W, 2), blended over each cell by smoothstep (`ramp` None: smooth noise) or by a
    linear step `ramp` (H, W, 2) cells wide at mid-cell (blocks whose edges are anti-aliased)."""
    base = np.floor(coords)
    frac = coords - base
    if ramp is None:
        weight = frac * frac * (3.0 - 2.0 * frac)
    else:
        weight = np.clip((frac - 0.5) / ramp + 0.5, 0.0, 1.0)
    base = base.astype(np.int64)
    total = np.zeros(coords.shape[:2])
    for corner in np.ndindex(2, 2):
        value = _hash_unit(base[..., 0] + corner[0], base[..., 1] + corner[1], box_index, face_axis,
                           np.int64(key) + 1)
        total += value * np.prod(np.where(np.array(corner) == 1, weight, 1.0 - weight), axis=-1)
    return total


def _face_footprint(rays: np.ndarray, R: np.ndarray, K: np.ndarray, depth: np.ndarray, face_axis: np.ndarray,
                    axes: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Metres per pixel (H, W, 2) along the face's two axes where each pixel's ray meets its face: a pixel step
    turns the ray (H, W, 3) by R^T e / f, and the hit point slides along the face by
    depth (dr - r (n . dr) / (n . r)) for the face normal n."""
    along = []
    for step in (R[0] / K[0, 0], R[1] / K[1, 1]):  # world ray change per pixel in u, then v
        n_step = step[face_axis]
        with np.errstate(divide="ignore", invalid="ignore"):
            n_ray = np.take_along_axis(rays, face_axis[..., None], -1)[..., 0]
            slide = depth[..., None] * (step - rays * (n_step / n_ray)[..., None])
        along.append(np.stack([np.take_along_axis(slide, a[..., None], -1)[..., 0] for a in axes], -1))
    return np.nan_to_num(np.hypot(*along), nan=np.inf, posinf=np.inf)


def _surface_shade(points: np.ndarray, footprint: np.ndarray, cell: np.ndarray, box_index: np.ndarray,
                   face_axis: np.ndarray, axes: tuple[np.ndarray, np.ndarray], texture_seed: int) -> np.ndarray:
    """Surface brightness in [0, 1] (H, W): hashed blocks of `cell` metres (H, W) plus NOISE_OCTAVES of smooth
    noise, each band-limited by the pixel footprint (H, W, 2) as a camera's pixels average: block edges ramp
    over one pixel, and detail under 3 pixels a cell fades to its mean, gone at 1 (aliased detail differs from
    view to view, and matches on it are wrong)."""
    coords = np.stack([np.take_along_axis(points, a[..., None], -1)[..., 0] for a in axes], -1) / cell[..., None]
    with np.errstate(divide="ignore"):  # sky pixels have no footprint; their shade is not used
        pixels_per_cell = cell[..., None] / footprint  # (H, W, 2)

    def band_limited(value: np.ndarray, lattice: float) -> np.ndarray:
        visible = np.clip(np.min(pixels_per_cell, axis=-1) * lattice / 2.0 - 0.5, 0.0, 1.0)
        return 0.5 + visible * (value - 0.5)

    blocks = band_limited(_lattice_noise(coords, np.maximum(1.0 / pixels_per_cell, 1e-3), box_index, face_axis,
                                         texture_seed), 1.0)
    grain = sum(weight * band_limited(_lattice_noise(coords / scale, None, box_index, face_axis,
                                                     1000 * texture_seed + octave), scale)
                for octave, (scale, weight) in enumerate(NOISE_OCTAVES))
    mixed = 0.4 * blocks + 0.6 * grain / sum(weight for _, weight in NOISE_OCTAVES)
    return np.clip(0.5 + CONTRAST * (mixed - 0.5), 0.0, 1.0)  # averaging octaves narrows the spread


def render(boxes: list[Box], K: np.ndarray, pose: np.ndarray, size: tuple[int, int], seed: int,
           texture_seed: int = 0) -> dict:
    """Ray-box render on the pixel grid (pixel centres at integer u, v). The surfaces' texture follows
    `texture_seed` (one per scene: every view sees the same texture), the image noise `seed` (one per view).

    Returns depth float32 (H, W) (z-depth, 0 = sky), normals float32 (H, W, 3) camera frame towards the
    camera, box index int (H, W) (-1 = sky) and image uint8 (H, W, 3) RGB.
    """
    H, W = size
    R, t = pose[:3, :3], pose[:3, 3]
    centre = -R.T @ t
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    rays_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    rays = rays_cam @ R  # world directions, scaled so that t along them is the camera z-depth
    # one (H, W) plane per axis: elementwise ops on planes are much faster than reductions over a last axis of 3
    ray_planes = [np.ascontiguousarray(rays[..., axis]) for axis in range(3)]
    with np.errstate(divide="ignore"):
        inverse = [(1.0 / plane).astype(np.float32) for plane in ray_planes]
    depth = np.full((H, W), np.inf, np.float32)
    box_index = np.full((H, W), -1)
    face_axis = np.zeros((H, W), np.int64)
    for index, box in enumerate(boxes):
        near, far = [], []
        with np.errstate(invalid="ignore"):
            for axis in range(3):
                t1 = np.float32(box.lo[axis] - centre[axis]) * inverse[axis]
                t2 = np.float32(box.hi[axis] - centre[axis]) * inverse[axis]
                near.append(np.fmin(t1, t2))
                far.append(np.fmax(t1, t2))
        t_enter = np.maximum(np.maximum(near[0], near[1]), near[2])
        t_exit = np.minimum(np.minimum(far[0], far[1]), far[2])
        closer = (t_enter <= t_exit) & (t_enter > 1e-6) & (t_enter < depth)
        np.copyto(depth, t_enter, where=closer)
        np.copyto(box_index, index, where=closer)
        np.copyto(face_axis, np.where(near[0] >= t_enter, 0, np.where(near[1] >= t_enter, 1, 2)), where=closer)
    hit = box_index >= 0
    axis_onehot = np.eye(3)[face_axis]
    normals_world = -np.sign(np.choose(face_axis, ray_planes))[..., None] * axis_onehot
    normals = np.where(hit[..., None], normals_world @ R.T, 0.0).astype(np.float32)
    depth = np.where(hit, depth, 0.0)

    points = centre + rays * depth[..., None]
    axes = _face_axes(face_axis)
    cell = np.array([CELL_SIZES.get(b.category, 0.3) for b in boxes] + [1.0])[box_index]
    footprint = _face_footprint(rays, R, K, depth, face_axis, axes)
    shade = _surface_shade(points, footprint, cell, box_index, face_axis, axes, texture_seed)
    base = np.array([BASE_COLOURS[b.category] for b in boxes] + [(0, 0, 0)], np.float64)[box_index]
    light = 0.6 + 0.4 * np.abs(normals_world @ np.array([0.3, 0.8, -0.5]))
    colour = base * (0.2 + 1.0 * shade)[..., None] * light[..., None]
    sky = np.array([120.0, 170.0, 230.0]) + 30.0 * (v / H)[..., None]
    image = np.where(hit[..., None], colour, sky)
    image += np.random.default_rng(seed).normal(0.0, 2.0, image.shape)
    return {"depth": depth.astype(np.float32), "normals": normals, "box_index": box_index,
            "image": np.clip(image, 0, 255).astype(np.uint8)}


def covisibility(depth_i, K, pose_i, depth_j, pose_j, stride: int = 4, rel_tol: float = 0.02) -> float:
    """Fraction of i's valid pixels (on a strided grid) that j sees at a consistent depth."""
    v, u = np.mgrid[0:depth_i.shape[0]:stride, 0:depth_i.shape[1]:stride]
    d = depth_i[v, u]
    valid = d > 0
    if not valid.any():
        return 0.0
    pixels = np.stack([u[valid], v[valid], np.ones(valid.sum())], axis=-1).astype(np.float64)
    points_i = (pixels @ np.linalg.inv(K).T) * d[valid][:, None]
    relative = pose_j @ np.linalg.inv(pose_i)
    points_j = points_i @ relative[:3, :3].T + relative[:3, 3]
    z = points_j[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        proj = points_j @ K.T
        uj, vj = np.rint(proj[:, 0] / z), np.rint(proj[:, 1] / z)
    H, W = depth_j.shape
    inside = (z > 0) & (uj >= 0) & (uj < W) & (vj >= 0) & (vj < H)
    seen = np.zeros_like(inside)
    dj = depth_j[vj[inside].astype(int), uj[inside].astype(int)]
    seen[inside] = (dj > 0) & (np.abs(dj - z[inside]) <= rel_tol * z[inside])
    return float(seen.mean())


def _write_panoptic(path: Path, box_index: np.ndarray, boxes: list[Box]) -> list[dict]:
    """Write the COCO-panoptic PNG (id = R + 256 G + 256^2 B, BGR file order); return its segments_info."""
    categories = [b.category for b in boxes] + [SKY]  # index -1 (sky) picks the last entry
    names = sorted({categories[i] for i in np.unique(box_index)})
    segment_of = {name: k + 1 for k, name in enumerate(names)}
    segment_ids = np.array([segment_of.get(name, 0) for name in categories])[box_index]
    rgb = np.stack([segment_ids % 256, (segment_ids // 256) % 256, segment_ids // 65536], axis=-1).astype(np.uint8)
    cv2.imwrite(str(path), rgb[..., ::-1])
    segments = []
    for name, segment_id in segment_of.items():
        rows, cols = np.nonzero(segment_ids == segment_id)
        segments.append({"id": segment_id, "category_id": COCO_CATEGORIES[name][0], "iscrowd": 0,
                         "area": int(rows.size), "bbox": [int(cols.min()), int(rows.min()),
                                                          int(np.ptp(cols)) + 1, int(np.ptp(rows)) + 1]})
    return segments


def _write_moge(folder: Path, jpeg: bytes, view: dict, K: np.ndarray, size) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "image.jpg").write_bytes(jpeg)
    valid = view["depth"] > 0
    write_exr(folder / "depth.exr", np.where(valid, view["depth"], np.inf).astype(np.float32))
    v, u = np.mgrid[0:size[0], 0:size[1]]
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(size)], axis=-1)
    write_exr(folder / "points.exr", np.where(valid[..., None], rays * view["depth"][..., None], np.inf))
    cv2.imwrite(str(folder / "mask.png"), valid.astype(np.uint8) * 255)
    encode_moge_normal_png(folder / "normal.png", view["normals"], valid)
    (folder / "fov.json").write_text(json.dumps(K_to_fov(K, size)))


def _object_array(items) -> np.ndarray:
    array = np.empty(len(items), dtype=object)
    for k, item in enumerate(items):
        array[k] = item
    return array


def make_demo_dataset(root, *, n_scenes: int = 2, n_images: int = 4, size: tuple[int, int] = (120, 160),
                      seed: int = 0, first_scene: int = 1) -> DemoDataset:
    """Write the demo tree under `root` and describe it. Scenes are "0001", "0002", ... (numbered from
    `first_scene`, so calls with other sizes can add scenes to the same tree); images "view000" ...

    Layout (paths relative to root):
      phoenix/S6/zl548/MegaDepth_v1/<scene>/dense0/{imgs/<stem>.jpg, depths/<stem>.h5 (dataset "depth")}
      scene_info_0.1_0.7/<scene>_0.npz   LoFTR-style: image_paths, depth_paths, intrinsics, poses, pair_infos
      moge/<scene>/<stem>/{image.jpg, depth.exr, points.exr, mask.png, normal.png, fov.json}
      segmentation/<scene>/{<stem>.png, panoptic.json}   COCO panoptic
    """
    root = Path(root)
    H, W = size
    images, scene_infos, seg_jsons, all_pairs = [], {}, {}, []
    for scene_number in range(first_scene - 1, first_scene - 1 + n_scenes):
        scene = f"{scene_number + 1:04d}"
        rng = np.random.default_rng([seed, scene_number])
        boxes = _scene_boxes(rng)
        K, poses = _cameras(rng, n_images, size)
        texture_seed = int(rng.integers(1 << 20))
        dense = Path(MEGADEPTH_DIR) / scene / "dense0"
        seg_dir = Path("segmentation") / scene
        for sub in (dense / "imgs", dense / "depths", seg_dir):
            (root / sub).mkdir(parents=True, exist_ok=True)
        views, annotations, scene_images = [], [], []
        for k, pose in enumerate(poses):
            stem = f"view{k:03d}"
            view = render(boxes, K, pose, size, seed=int(rng.integers(1 << 31)), texture_seed=texture_seed)
            views.append(view)
            item = DemoImage(name=f"{scene}/{stem}", scene=scene, stem=stem,
                             image=str(dense / "imgs" / f"{stem}.jpg"), depth=str(dense / "depths" / f"{stem}.h5"),
                             moge=str(Path("moge") / scene / stem), segmentation=str(seg_dir / f"{stem}.png"),
                             K=K.copy(), pose=pose)
            _, jpeg = cv2.imencode(".jpg", view["image"][..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
            (root / item.image).write_bytes(jpeg.tobytes())
            with h5py.File(root / item.depth, "w") as out:
                out.create_dataset("depth", data=view["depth"], compression="gzip",
                                   chunks=(min(64, H), min(64, W)))
            _write_moge(root / item.moge, jpeg.tobytes(), view, K, size)
            segments = _write_panoptic(root / item.segmentation, view["box_index"], boxes)
            annotations.append({"image_id": f"{scene}_{stem}", "file_name": f"{stem}.png", "segments_info": segments})
            scene_images.append(item)
        categories = [{"id": cid, "name": name, "isthing": isthing} for name, (cid, isthing) in COCO_CATEGORIES.items()]
        seg_json = seg_dir / "panoptic.json"
        (root / seg_json).write_text(json.dumps({"annotations": annotations, "categories": categories}))

        pair_infos = []
        for i in range(n_images):
            for j in range(i + 1, n_images):
                overlap = min(covisibility(views[i]["depth"], K, poses[i], views[j]["depth"], poses[j]),
                              covisibility(views[j]["depth"], K, poses[j], views[i]["depth"], poses[i]))
                if overlap > 0:
                    pair_infos.append(((i, j), overlap, np.zeros((0, 2), np.float32)))
                    all_pairs.append((scene_images[i].name, scene_images[j].name, overlap))
        info = root / SCENE_INFO_DIR / f"{scene}_0.npz"
        info.parent.mkdir(parents=True, exist_ok=True)
        np.savez(info, image_paths=_object_array([m.image for m in scene_images]),
                 depth_paths=_object_array([m.depth for m in scene_images]),
                 intrinsics=_object_array([K.copy() for _ in scene_images]),
                 poses=_object_array([m.pose for m in scene_images]), pair_infos=_object_array(pair_infos))
        scene_infos[scene] = str(info.relative_to(root))
        seg_jsons[scene] = str(seg_json)
        images.extend(scene_images)
    return DemoDataset(root=root, images=images, scene_infos=scene_infos, segmentation_json=seg_jsons,
                       pairs=all_pairs)
