"""Index a COLMAP reconstruction (your own SfM, or MegaDepth's Undistorted_SfM/<scene>/sparse) with pycolmap.

    <root>/sparse/cameras|images|points3D .bin or .txt   (rigs, frames too from COLMAP >= 3.12; legacy
                                                          three-file models are read as well)
    <root>/images/<image name>                           (the name as the model writes it, subfolders kept)
    <root>/stereo/depth_maps/<image name>.geometric.bin  (else .photometric.bin; or <stem>.h5 / <stem>.npy)
K comes from each undistorted camera, the pose is the image's world-to-camera, and pairs come from the
covisibility of the model's 3D points as D2-Net's MegaDepth preprocessing computes it.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import numpy as np
from scipy import sparse

from ..errors import ConfigError, InputError, InternalError
from .colmap_files import MODEL_FILES, RIG_FILES, ModelTables, check_references, read_binary_tables, tables_of
from .images import image_size
from .indexing import IndexResult, add_checked
from .input_section import InputConfig
from .manifest import SampleRecord
from .policy import InputPolicy, applied, folder_flags, folder_in_root, input_file

DEFAULT_DEPTH = "stereo/depth_maps"
UNDISTORT_HINT = ("undistort the images first: colmap image_undistorter --image_path IMAGES --input_path SPARSE "
                  "--output_path DENSE, then index DENSE (its images/, sparse/ and stereo/)")
NO_DEPTH_HINT = ("no MVS depth map (colmap patch_match_stereo writes them); to keep the image without one: "
                 "labelgen index colmap --allow-missing-depth, labelgen run --set input.allow_missing_depth=true "
                 "(relative pose needs no depth; a run takes MoGe-2's, teachers.normals.model=moge)")
PINHOLE_TOLERANCE_PX = 1e-3  # a camera whose projection strays further from its K's is not a pinhole
# (suffix appended to the image name, or to its stem, depth_format)
DEPTH_CANDIDATES = ((".geometric.bin", True, "colmap"), (".photometric.bin", True, "colmap"),
                    (".h5", False, "h5"), (".npy", False, "npy"))


def _pycolmap():
    try:
        import pycolmap
    except ImportError:
        raise ConfigError("input.kind colmap reads models with pycolmap, which is not installed",
                          hint="pip install 'labelgen[colmap]'") from None
    return pycolmap


def _model_format(sparse_dir: Path) -> str:
    """"bin" or "txt", chosen as COLMAP does (binary when all three .bin files are there); the model's files
    are checked to be regular files inside the data root."""
    for suffix in ("bin", "txt"):
        if all(os.path.lexists(sparse_dir / f"{name}.{suffix}") for name in MODEL_FILES):
            for name in MODEL_FILES + RIG_FILES:
                if os.path.lexists(sparse_dir / f"{name}.{suffix}"):
                    input_file(sparse_dir / f"{name}.{suffix}", what="COLMAP model file", missing_kind="bad_model")
            return suffix
    nested = sorted(p.name for p in sparse_dir.iterdir() if p.is_dir()) if sparse_dir.is_dir() else []
    target = f"one model, e.g. {sparse_dir.name}/{nested[0]}" if nested else "the folder holding cameras.bin"
    raise ConfigError(f"no COLMAP model (cameras, images, points3D as .bin or .txt) in {sparse_dir}",
                      hint=f"point the model folder at {target} (labelgen index colmap: --sparse; labelgen run: "
                           "--set input.sparse=...)")


def load_model(sparse_dir: Path):
    """The pycolmap.Reconstruction in `sparse_dir`, once its files are checked (labelgen.io.colmap_files):
    InputError kind "truncated_model" when a .bin file is not the size its records need (COLMAP reads a cut
    file silently, filling in what is missing), "inconsistent_model" when the files' references to each other
    do not hold, "unreadable_model" when pycolmap cannot read it."""
    return _load(sparse_dir, with_model=True)[0]


def load_tables(sparse_dir: Path) -> ModelTables:
    """The model's checked tables (ids, poses, observations, points: labelgen.io.colmap_files), as load_model
    checks them; a binary model is not read by pycolmap for them."""
    return _load(sparse_dir, with_model=False)[1]


def _load(sparse_dir: Path, *, with_model: bool):
    pycolmap = _pycolmap()
    suffix, tables = _model_format(sparse_dir), None
    if suffix == "bin":  # walked before pycolmap reads it: pycolmap may loop for minutes on a cut file
        tables = read_binary_tables(sparse_dir)
        check_references(tables, sparse_dir)
        if not with_model:
            return None, tables
    try:
        model = pycolmap.Reconstruction(str(sparse_dir))
    except Exception as err:  # noqa: BLE001 - pycolmap raises ValueError, IndexError ... for damaged files
        raise InputError(f"pycolmap cannot read the model: {' '.join(str(err).split())}", path=sparse_dir,
                         kind="unreadable_model",
                         hint="the model is damaged or incomplete; export it again (colmap model_converter)") from None
    if tables is None:
        tables = tables_of(model, suffix)
        check_references(tables, sparse_dir)
    return model, tables


def _depth_for(depth_dir: Path | None, image_name: str) -> tuple[Path, str] | None:
    if depth_dir is None:
        return None
    stem = PurePosixPath(image_name).with_suffix("").as_posix()
    for suffix, on_name, depth_format in DEPTH_CANDIDATES:
        path = depth_dir / f"{image_name if on_name else stem}{suffix}"
        if os.path.lexists(path):  # a FIFO or folder by that name is found too, and refused by the checks
            return path, depth_format
    return None


def pinhole_error_px(camera) -> float:
    """Largest distance (px), over a 5 x 5 grid of pixels spanning the image, between a pixel and where the
    camera projects the ray its K gives that pixel: 0 for a pinhole projection, > 0 for distortion or a
    fisheye projection (pycolmap's is_undistorted() holds for a fisheye model with zero distortion), NaN
    when K is not finite and invertible (refused as bad_intrinsics)."""
    (fx, _, cx), (_, fy, cy), _ = camera.calibration_matrix()
    u, v = (axis.ravel() for axis in np.meshgrid(np.linspace(0, camera.width, 5),
                                                 np.linspace(0, camera.height, 5)))
    with np.errstate(divide="ignore", invalid="ignore"):
        rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=1)
    if not np.isfinite(rays).all():
        return float("nan")
    projected = camera.img_from_cam(rays, check_cheirality=False)
    return float(np.max(np.hypot(projected[:, 0] - u, projected[:, 1] - v)))


def _check_camera_size(image_path: Path, camera) -> None:
    """K belongs to the camera's W x H: an image of another size (resized) would get a wrong K."""
    H, W = image_size(image_path)
    if (H, W) != (camera.height, camera.width):
        raise InputError(f"image is {W}x{H} but its COLMAP camera {camera.camera_id} is {camera.width}x"
                         f"{camera.height}", path=image_path, kind="bad_intrinsics",
                         hint="give the images the model was made from (colmap image_undistorter's images/)")


def _sample_name(image_name: str, scene: str | None) -> str:
    stem = PurePosixPath(image_name).with_suffix("").as_posix()
    return f"{scene}/{stem}" if scene else stem


def _record(model, image, *, root: Path, images_dir: Path, depth_dir: Path | None, scene: str | None,
            source: str) -> SampleRecord:
    """The sample of one model image (a model holds registered images only, so each has a pose); InputError
    for a distorted camera, a resized image, or a name that leaves the image folder."""
    camera = model.cameras[image.camera_id]
    image_path = images_dir / image.name
    if PurePosixPath(image.name).is_absolute() or ".." in PurePosixPath(image.name).parts:
        raise InputError(f"image name {image.name!r} leaves the image folder", path=images_dir, kind="outside_root",
                         hint="COLMAP image names are paths relative to the image folder")
    if not camera.is_undistorted():
        raise InputError(f"camera {image.camera_id} is {camera.model_name} with non-zero distortion (parameters "
                         f"{camera.params_to_string()})", path=image_path, kind="distorted_camera",
                         hint=UNDISTORT_HINT)
    if (stray := pinhole_error_px(camera)) > PINHOLE_TOLERANCE_PX:
        raise InputError(f"camera {image.camera_id} is {camera.model_name}, whose projection is not a pinhole's "
                         f"even without distortion (pixels move up to {stray:.3g} px from "
                         "where its K puts them)", path=image_path, kind="distorted_camera", hint=UNDISTORT_HINT)
    _check_camera_size(image_path, camera)
    pose = np.eye(4)
    pose[:3] = image.cam_from_world().matrix()
    depth = _depth_for(depth_dir, image.name)
    return SampleRecord(name=_sample_name(image.name, scene), image=image_path.relative_to(root).as_posix(), K=camera.calibration_matrix(),
                        depth=None if depth is None else depth[0].relative_to(root).as_posix(),
                        depth_format=None if depth is None else depth[1], pose=pose,
                        source={"colmap": source, "image_id": int(image.image_id)})


@dataclass
class Covisibility:
    """The 3D points each image sees: points[k] sorted int64 rows of the model's point table, ndepth[k] their
    depth in image k over its mean focal length (D2-Net's normalised depth), both (n_k,)."""

    points: list[np.ndarray]
    ndepth: list[np.ndarray]
    num_points: int

    @classmethod
    def of(cls, model, images) -> Covisibility:
        point_ids = np.array(sorted(model.points3D), np.int64)
        xyz1 = np.ones((len(point_ids), 4))
        for row, point_id in enumerate(point_ids.tolist()):
            xyz1[row, :3] = model.points3D[point_id].xyz
        points, ndepth = [], []
        for image in images:
            seen = np.unique(np.array([p.point3D_id for p in image.get_observation_points2D()], np.int64))
            rows = np.searchsorted(point_ids, seen)
            # a point the model lacks would be counted as another point's row
            if np.any(rows >= len(point_ids)) or not np.array_equal(point_ids[rows], seen):
                raise InternalError(f"image {image.image_id} ({image.name}) sees 3D points the model does not "
                                    "hold, which load_model's reference checks should have refused",
                                    hint="a labelgen bug: please report it with the model")
            points.append(rows)
            depth = xyz1[rows] @ image.cam_from_world().matrix()[2]
            ndepth.append(depth / model.cameras[image.camera_id].mean_focal_length())
        return cls(points, ndepth, len(point_ids))

    def shared_counts(self) -> sparse.csr_matrix:
        """(n_images, n_images) number of 3D points seen by both images, upper triangle (i < j) only."""
        rows = np.repeat(np.arange(len(self.points)), [len(points) for points in self.points])
        columns = np.concatenate(self.points) if self.points else np.zeros(0, np.int64)
        incidence = sparse.csr_matrix((np.ones(len(rows), np.int64), (rows, columns)),
                                      shape=(len(self.points), self.num_points))
        return sparse.triu(incidence @ incidence.T, k=1).tocsr()

    def scale_ratio(self, i: int, j: int) -> float:
        """D2-Net's scale ratio of a pair: min over shared points of max(d_i / d_j, d_j / d_i)."""
        _, in_i, in_j = np.intersect1d(self.points[i], self.points[j], assume_unique=True, return_indices=True)
        d_i, d_j = self.ndepth[i][in_i], self.ndepth[j][in_j]
        return float(np.min(np.maximum(d_i / d_j, d_j / d_i)))


def covisible_pairs(cover: Covisibility, names: list[str], *, min_overlap: float, max_overlap: float,
                    max_scale_ratio: float | None) -> tuple[list[tuple[str, str, float]], dict]:
    """Pairs (name_i, name_j, overlap) with i < j and min_overlap < overlap <= max_overlap (and scale ratio
    <= max_scale_ratio), where overlap = min of the directed overlaps shared / seen_by_i and shared / seen_by_j,
    as the scene_info route combines D2-Net's matrix; and {(name_i, name_j): (overlap_i, overlap_j)} where
    the two directions differ."""
    seen = [len(points) for points in cover.points]
    shared = cover.shared_counts().tocoo()
    pairs, directed = [], {}
    for i, j, count in sorted(zip(shared.row.tolist(), shared.col.tolist(), shared.data.tolist())):
        overlap_i, overlap_j = count / seen[i], count / seen[j]
        if max(overlap_i, overlap_j) > 1:  # shared points are points of both: never more than either sees
            raise InternalError(f"pair {names[i]} - {names[j]} shares {count} 3D points, more than one of them "
                                f"sees ({seen[i]}, {seen[j]})", hint="a labelgen bug: please report it with the model")
        overlap = min(overlap_i, overlap_j)
        if not min_overlap < overlap <= max_overlap:
            continue
        if max_scale_ratio is not None and cover.scale_ratio(i, j) > max_scale_ratio:
            continue
        pairs.append((names[i], names[j], overlap))
        if overlap_i != overlap_j:
            directed[names[i], names[j]] = (overlap_i, overlap_j)
    return pairs, directed


def check_pair_limits(min_overlap: float, max_overlap: float, max_scale_ratio: float | None) -> None:
    """ConfigError unless 0 <= min_overlap <= max_overlap <= 1 and max_scale_ratio is None or >= 1."""
    if not 0.0 <= min_overlap <= max_overlap <= 1.0:
        raise ConfigError(f"need 0 <= min_overlap ({min_overlap}) <= max_overlap ({max_overlap}) <= 1",
                          hint="input.min_overlap / input.max_overlap (labelgen index colmap: --min-overlap / "
                               "--max-overlap) are fractions of shared 3D points")
    if max_scale_ratio is not None and max_scale_ratio < 1.0:
        raise ConfigError(f"max_scale_ratio must be >= 1 or null, got {max_scale_ratio}",
                          hint="input.max_scale_ratio (labelgen index colmap: --max-scale-ratio) bounds "
                               "max(d_i / d_j, d_j / d_i) >= 1")


def index_colmap(root, *, sparse_dir="sparse", images="images", depth=None, scene: str | None = None,
                 min_overlap: float = 0.0, max_overlap: float = 1.0, max_scale_ratio: float | None = None,
                 require_depth: bool = True, policy: InputPolicy | None = None) -> IndexResult:
    """Index the COLMAP model in `sparse_dir` with its images in `images` and depth maps in `depth` (default
    stereo/depth_maps when it exists), all relative to `root` or absolute inside it, into records, pairs and
    problems. Sample names are the image names without suffix, under `scene/` when given. A model that cannot
    be read, or holds no image, stops the index (InputError); a bad image or depth map costs its sample only.
    require_depth=False keeps an image without a depth map as a record with depth None (relative pose needs
    none; a run takes MoGe-2's depth for it)."""
    root = Path(root)
    if not root.is_dir():
        raise ConfigError(f"data root {root} is not a folder")
    check_pair_limits(min_overlap, max_overlap, max_scale_ratio)
    if depth is None and (root / DEFAULT_DEPTH).is_dir():
        depth = DEFAULT_DEPTH
    sparse_path, images_dir, depth_dir = (folder_in_root(root, folder, key, "colmap") for key, folder in
                                          (("sparse", sparse_dir), ("images", images), ("depth", depth)))
    for key, folder in (("images", images_dir), ("depth", depth_dir)):
        if folder is not None and not folder.is_dir():
            raise ConfigError(f"the {key} folder {folder} is not a folder",
                              hint=folder_flags("colmap", key))
    with applied(policy, root):
        model = load_model(sparse_path)
        if not model.images:
            raise InputError("the COLMAP model holds no image", path=sparse_path, kind="empty_model",
                             hint="give a model the mapper registered images in, e.g. the largest of sparse/0, "
                                  "sparse/1 ... (labelgen index colmap: --sparse; labelgen run: --set "
                                  "input.sparse=...)")
        result, kept, seen = IndexResult(), [], set()
        source = sparse_path.relative_to(root).as_posix()
        for image_id in sorted(model.images):
            image = model.images[image_id]
            try:
                record = _record(model, image, root=root, images_dir=images_dir, depth_dir=depth_dir, scene=scene,
                                 source=source)
            except InputError as err:
                result.add_problem(err, _sample_name(image.name, scene))
                continue
            if record.name in seen:
                result.add_problem(InputError(f"another image is also named {record.name}; the first is kept",
                                              path=root / record.image, kind="duplicate_image"), record.name)
                continue
            seen.add(record.name)
            before = len(result.records)
            add_checked(result, root, record, require_depth=require_depth, missing_depth_hint=NO_DEPTH_HINT)
            if len(result.records) > before:
                kept.append(image)
    result.pairs, result.directed_overlaps = covisible_pairs(
        Covisibility.of(model, kept), [record.name for record in result.records], min_overlap=min_overlap,
        max_overlap=max_overlap, max_scale_ratio=max_scale_ratio)
    return result


@dataclass(frozen=True)
class ColmapInput(InputConfig):
    """input.* of kind colmap (see index_colmap)."""

    sparse: str = "sparse"               # the model folder (cameras, images, points3D)
    images: str = "images"
    depth: str | None = None             # depth map folder; default stereo/depth_maps when it exists
    scene: str | None = None             # sample names <scene>/<stem> (MegaDepth: the scene id)
    max_overlap: float = 1.0
    max_scale_ratio: float | None = None  # D2-Net's depth scale ratio of a pair; None: no limit
    allow_missing_depth: bool = False   # keep images without a depth map (MoGe-2's depth labels them: teachers.*)

    def __post_init__(self):
        check_pair_limits(self.min_overlap, self.max_overlap, self.max_scale_ratio)


def index_colmap_input(cfg: ColmapInput, out_dir: Path) -> tuple[Path, IndexResult]:
    root = Path(cfg.root)
    return root, index_colmap(root, sparse_dir=cfg.sparse, images=cfg.images, depth=cfg.depth, scene=cfg.scene,
                              min_overlap=cfg.min_overlap, max_overlap=cfg.max_overlap,
                              max_scale_ratio=cfg.max_scale_ratio, require_depth=not cfg.allow_missing_depth,
                              policy=cfg.policy())
