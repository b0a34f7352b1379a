"""A COLMAP model's files as tables (ids, the references between them, the geometry the depth check takes),
read and checked before the model is trusted.

A binary model is walked record by record here, before pycolmap reads it: a file cut short or padded is
"truncated_model" (pycolmap reads past the end of a cut file, filling in what is missing, and a cut
frames.bin made it loop for minutes). The references between the files (images -> cameras and 3D points,
3D point tracks -> images and their 2D points, rigs -> cameras, frames -> rigs and images) are then checked
on these tables, for a text model on what pycolmap read: a model out of step is "inconsistent_model".
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError

MODEL_FILES = ("cameras", "images", "points3D")
RIG_FILES = ("rigs", "frames")           # COLMAP >= 3.12 writes these too
INVALID_POINT3D = np.uint64(2**64 - 1)   # a 2D point without a 3D point
CAMERA_SENSOR = 0                        # COLMAP's SensorType::CAMERA
EXPORT_HINT = "export the model again, all its files together, with colmap model_converter"
# one 2D point of images.bin: x, y, point3D_id; one track element of points3D.bin: image_id, point2D_idx
POINT2D = np.dtype([("xy", "<f8", 2), ("point3D_id", "<u8")])
TRACK_ELEMENT = np.dtype([("image_id", "<u4"), ("point2D_idx", "<u4")])


@dataclass
class ModelTables:
    """The ids a model's files hold and refer to, and the geometry the depth check takes. observations[k]:
    uint64 (n_k,) the 3D point id of each 2D point of image k (INVALID_POINT3D for none), observation_xy[k]
    float64 (n_k, 2) where it lies (COLMAP pixel coordinates); cam_from_world[k] float64 (3, 4) image k's pose;
    point_xyz float64 (P, 3) the 3D points' positions; track_*: int64 (T,) the track elements of every 3D point;
    rigs: rig id -> its sensors as (type, id); frames: frame id -> (rig id, its data as (type, sensor id,
    data id)); both None for a legacy three-file model."""

    suffix: str
    camera_ids: set[int] = field(default_factory=set)
    image_ids: list[int] = field(default_factory=list)
    image_names: list[str] = field(default_factory=list)
    image_cameras: list[int] = field(default_factory=list)
    observations: list[np.ndarray] = field(default_factory=list)
    observation_xy: list[np.ndarray] = field(default_factory=list)
    cam_from_world: list[np.ndarray] = field(default_factory=list)
    point_xyz: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    point_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint64))
    track_points: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint64))
    track_images: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    track_indices: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    rigs: dict[int, list[tuple[int, int]]] | None = None
    frames: dict[int, tuple[int, list[tuple[int, int, int]]]] | None = None


class _Records:
    """Little-endian reads from one file, each checked to lie inside it."""

    def __init__(self, path: Path, what: str):
        self.path, self.what, self.data, self.at = path, what, path.read_bytes(), 0
        self.read: int | None = None  # the record being read (None: the count before them), for the message

    def take(self, fmt: str) -> tuple:
        size = struct.calcsize("<" + fmt)
        self._need(size)
        values = struct.unpack_from("<" + fmt, self.data, self.at)
        self.at += size
        return values

    def array(self, dtype: np.dtype, count: int) -> np.ndarray:
        self._need(dtype.itemsize * count)
        values = np.frombuffer(self.data, dtype, count, self.at)
        self.at += dtype.itemsize * count
        return values

    def skip(self, size: int) -> int:
        """Step over `size` bytes; returns where they start."""
        self._need(size)
        self.at += size
        return self.at - size

    def gather(self, starts: np.ndarray, counts: np.ndarray, dtype: np.dtype) -> np.ndarray:
        """The records of `dtype` in the runs of counts[k] of them from byte starts[k] on (skipped before), as
        one (sum(counts),) array: one copy, however many runs (a concatenate of structured arrays is slow)."""
        within = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)  # j of run k
        at = np.repeat(starts, counts) + within * dtype.itemsize
        raw = np.frombuffer(self.data, np.uint8)[at[:, None] + np.arange(dtype.itemsize)]
        return raw.view(dtype).reshape(-1)

    def name(self) -> str:
        end = self.data.find(b"\0", self.at)
        if end < 0:
            self._need(len(self.data) - self.at + 1)
        try:
            name = self.data[self.at:end].decode("utf-8")
        except UnicodeDecodeError:  # pycolmap would hand it on as bytes Python cannot make a str of
            raise InputError(f"the name of {self.what} record {self.read + 1} is not UTF-8: "
                             f"{self.data[self.at:end]!r}", path=self.path, kind="unreadable_model",
                             hint=f"the file is damaged; {EXPORT_HINT}") from None
        self.at = end + 1
        return name

    def _need(self, size: int) -> None:
        if self.at + size > len(self.data):
            inside = "its record count" if self.read is None else f"{self.what} record {self.read + 1}"
            raise InputError(f"{len(self.data)} bytes, which end inside {inside}",
                             path=self.path, kind="truncated_model",
                             hint=f"the file was cut short or damaged; {EXPORT_HINT}")

    def count(self) -> int:
        """The record count the file starts with; one that not even one byte per record could hold is refused
        at once (a damaged count must not make the walk allocate for it)."""
        (count,) = self.take("Q")
        if count > len(self.data) - self.at:
            raise InputError(f"{len(self.data)} bytes, too few for the {count} {self.what} record(s) it declares",
                             path=self.path, kind="truncated_model",
                             hint=f"the file was cut short or damaged; {EXPORT_HINT}")
        return count

    def end(self, count: int) -> None:
        if self.at != len(self.data):
            raise InputError(f"{len(self.data)} bytes, but the {count} {self.what} record(s) it declares need "
                             f"{self.at}", path=self.path, kind="truncated_model",
                             hint=f"the file was cut short, padded or damaged; {EXPORT_HINT}")


def pose_matrix(pose) -> np.ndarray:
    """(3, 4) [R | t] of COLMAP's qw, qx, qy, qz, tx, ty, tz (the quaternion normalised)."""
    w, x, y, z = np.asarray(pose[:4], np.float64) / (np.linalg.norm(pose[:4]) or 1.0)
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    return np.column_stack([R, np.asarray(pose[4:], np.float64)])


def _camera_params(model_id: int, path: Path) -> int:
    import pycolmap

    try:
        return len(pycolmap.Camera.create_from_model_id(1, pycolmap.CameraModelId(model_id), 1.0, 1, 1).params)
    except (ValueError, TypeError):
        raise InputError(f"camera model id {model_id} is not one COLMAP knows", path=path, kind="unreadable_model",
                         hint=f"the file is damaged or from a newer COLMAP; {EXPORT_HINT}") from None


def _read_cameras(records: _Records, tables: ModelTables) -> None:
    count = records.count()
    for k in range(count):
        records.read = k
        camera_id, model_id, _, _ = records.take("IiQQ")
        records.array(np.dtype("<f8"), _camera_params(model_id, records.path))
        tables.camera_ids.add(camera_id)
    records.end(count)


def _read_images(records: _Records, tables: ModelTables) -> None:
    count = records.count()
    for k in range(count):
        records.read = k
        image_id, *pose, camera_id = records.take("I7dI")
        tables.image_ids.append(image_id)
        tables.image_cameras.append(camera_id)
        tables.cam_from_world.append(pose_matrix(pose))
        tables.image_names.append(records.name())
        (num_points,) = records.take("Q")
        points2D = records.array(POINT2D, num_points)
        tables.observations.append(points2D["point3D_id"])
        tables.observation_xy.append(points2D["xy"])
    records.end(count)


def _read_points(records: _Records, tables: ModelTables) -> None:
    count = records.count()
    ids, lengths, starts = (np.zeros(count, dtype) for dtype in (np.uint64, np.int64, np.int64))
    xyz = np.zeros((count, 3))
    for k in range(count):
        records.read = k
        values = records.take("Q3d3BdQ")  # id, xyz, rgb, error, track length
        starts[k] = records.skip(TRACK_ELEMENT.itemsize * values[8])  # first: a damaged length overflows int64
        ids[k], xyz[k], lengths[k] = values[0], values[1:4], values[8]
    records.end(count)
    track = records.gather(starts, lengths, TRACK_ELEMENT)
    tables.point_ids, tables.point_xyz, tables.track_points = ids, xyz, np.repeat(ids, lengths)
    tables.track_images, tables.track_indices = (track[key].astype(np.int64) for key in TRACK_ELEMENT.names)


def _read_rigs(records: _Records, tables: ModelTables) -> None:
    count, tables.rigs = records.count(), {}
    for k in range(count):
        records.read = k
        rig_id, num_sensors = records.take("II")
        sensors = [records.take("iI")] if num_sensors else []
        for _ in range(max(num_sensors - 1, 0)):
            sensor_type, sensor_id, has_pose = records.take("iIB")
            if has_pose:
                records.take("7d")
            sensors.append((sensor_type, sensor_id))
        tables.rigs[rig_id] = sensors
    records.end(count)


def _read_frames(records: _Records, tables: ModelTables) -> None:
    count, tables.frames = records.count(), {}
    for k in range(count):
        records.read = k
        frame_id, rig_id, *_, num_data = records.take("II7dI")
        tables.frames[frame_id] = (rig_id, [records.take("iIQ") for _ in range(num_data)])
    records.end(count)


# in the order pycolmap reads them; "rigs" and "frames" only from COLMAP 3.12 on
READERS = {"rigs": (_read_rigs, "rig"), "cameras": (_read_cameras, "camera"), "frames": (_read_frames, "frame"),
           "images": (_read_images, "image"), "points3D": (_read_points, "3D point")}


def read_binary_tables(sparse_dir: Path) -> ModelTables:
    """Walk every .bin file of the model in `sparse_dir` (the rig and frame files where present); InputError
    "truncated_model" naming the file when one is not exactly the size its records need."""
    tables = ModelTables("bin")
    for name, (read, what) in READERS.items():
        path = sparse_dir / f"{name}.bin"
        if name in MODEL_FILES or path.exists():
            read(_Records(path, what), tables)
    return tables


def tables_of(model, suffix: str) -> ModelTables:
    """The tables of a model pycolmap has read (a text model, whose files are not walked here)."""
    tables = ModelTables(suffix, camera_ids=set(model.cameras))
    for image_id in sorted(model.images):
        image = model.images[image_id]
        tables.image_ids.append(image_id)
        tables.image_names.append(image.name)
        tables.image_cameras.append(image.camera_id)
        tables.cam_from_world.append(image.cam_from_world().matrix())
        tables.observations.append(np.array([p.point3D_id for p in image.points2D], np.uint64))
        tables.observation_xy.append(np.array([p.xy for p in image.points2D], np.float64).reshape(-1, 2))
    points = [(point_id, element.image_id, element.point2D_idx) for point_id, point in sorted(model.points3D.items())
              for element in point.track.elements]
    tables.point_ids = np.array(sorted(model.points3D), np.uint64)
    tables.point_xyz = np.array([model.points3D[point_id].xyz for point_id in sorted(model.points3D)]).reshape(-1, 3)
    track = np.array(points, np.int64).reshape(-1, 3)
    tables.track_points, tables.track_images, tables.track_indices = track[:, 0].astype(np.uint64), track[:, 1], track[:, 2]
    return tables


class _OutOfStep:
    """Raises the "inconsistent_model" error: the files named, then the first reference that is wrong."""

    def __init__(self, sparse_dir: Path, suffix: str):
        self.sparse_dir, self.suffix = sparse_dir, suffix

    def __call__(self, first: str, second: str, message: str):
        files = f"{first}.{self.suffix} and {second}.{self.suffix}"
        raise InputError(f"{files} are out of step: {message}", path=self.sparse_dir, kind="inconsistent_model",
                         hint=f"the files come from different exports, or one was edited; {EXPORT_HINT}")


def check_references(tables: ModelTables, sparse_dir: Path) -> None:
    """InputError "inconsistent_model" for the first reference between the model's files that does not hold."""
    fail, images = _OutOfStep(sparse_dir, tables.suffix), {image_id: k for k, image_id in enumerate(tables.image_ids)}
    for k, camera_id in enumerate(tables.image_cameras):
        if camera_id not in tables.camera_ids:
            fail("images", "cameras", f"image {tables.image_ids[k]} ({tables.image_names[k]}) has camera "
                                      f"{camera_id}, which cameras.{tables.suffix} does not hold")
    seen = _Observations(tables)
    _check_observations(tables, seen, fail)
    _check_tracks(tables, seen, fail)
    if tables.rigs is not None or tables.frames is not None:
        _check_rigs_and_frames(tables, images, fail)


class _Observations:
    """Every 2D point of every image, flat: point3D[o] the 3D point id 2D point o names (INVALID_POINT3D for
    none), image[o] its image's position in the tables, index[o] its index in that image, all (O,)."""

    def __init__(self, tables: ModelTables):
        self.counts = counts = np.array([len(observed) for observed in tables.observations], np.int64)
        self.offsets = np.cumsum(counts) - counts
        self.point3D = np.concatenate(tables.observations) if tables.observations else np.zeros(0, np.uint64)
        self.image = np.repeat(np.arange(len(counts)), counts)
        self.index = np.arange(len(self.point3D)) - np.repeat(self.offsets, counts)

    def describe(self, tables: ModelTables, o: int) -> str:
        k = int(self.image[o])
        return f"2D point {self.index[o]} of image {tables.image_ids[k]} ({tables.image_names[k]})"


def _check_observations(tables: ModelTables, seen: _Observations, fail) -> None:
    """Every 3D point an image's 2D point names is in the point file."""
    unknown = np.flatnonzero((seen.point3D != INVALID_POINT3D) & ~np.isin(seen.point3D, tables.point_ids))
    if len(unknown):
        o = int(unknown[0])
        fail("images", "points3D", f"{seen.describe(tables, o)} sees 3D point {seen.point3D[o]}, which "
                                   f"points3D.{tables.suffix} does not hold")


def _track_elements(tables: ModelTables, seen: _Observations):
    """Per track element (T,): known (its image is in the image file), inside (its 2D point index is one of
    that image's), image (the image's position in the tables), flat (its 2D point's position in `seen`), named
    (that 2D point names this 3D point back); image and flat are 0 where they do not apply."""
    ids = np.array(tables.image_ids, np.int64)
    order = np.argsort(ids, kind="stable")
    at = np.searchsorted(ids[order], tables.track_images)
    known = at < len(ids)
    known[known] = ids[order[at[known]]] == tables.track_images[known]
    image = np.zeros(len(at), np.int64)
    image[known] = order[at[known]]
    inside = known.copy()
    inside[known] = tables.track_indices[known] < seen.counts[image[known]]
    flat = np.zeros(len(at), np.int64)
    flat[inside] = seen.offsets[image[inside]] + tables.track_indices[inside]
    named = inside.copy()
    named[inside] = seen.point3D[flat[inside]] == tables.track_points[inside]
    return known, inside, image, flat, named


def _check_tracks(tables: ModelTables, seen: _Observations, fail) -> None:
    """Each track element names an image and one of its 2D points that names this 3D point back, and each
    2D point naming a 3D point is in that point's track once."""
    known, inside, image, flat, named = _track_elements(tables, seen)
    bad = np.flatnonzero(~named)
    if len(bad):
        e = int(bad[0])
        where = (f"3D point {tables.track_points[e]} has 2D point {tables.track_indices[e]} of image "
                 f"{tables.track_images[e]} in its track")
        if not known[e]:
            fail("points3D", "images", f"{where}, but images.{tables.suffix} holds no image {tables.track_images[e]}")
        if not inside[e]:
            fail("points3D", "images", f"{where}, but that image has {seen.counts[image[e]]} 2D points")
        named_here = seen.point3D[flat[e]]
        other = "no 3D point" if named_here == INVALID_POINT3D else f"3D point {named_here}"
        fail("points3D", "images", f"{where}, but images.{tables.suffix} gives that 2D point {other}")
    times = np.bincount(flat, minlength=len(seen.point3D))
    untracked = np.flatnonzero((seen.point3D != INVALID_POINT3D) & (times != 1))
    if len(untracked):
        o = int(untracked[0])
        fail("images", "points3D", f"{seen.describe(tables, o)} sees 3D point {seen.point3D[o]}, whose track in "
                                   f"points3D.{tables.suffix} lists it {'twice or more' if times[o] else 'not'}")


def _check_rigs_and_frames(tables: ModelTables, images: dict[int, int], fail) -> None:
    """Rigs hold known cameras; each frame belongs to a known rig and holds known images of its rig's
    cameras; each image is in exactly one frame."""
    if tables.rigs is None or tables.frames is None:
        fail("rigs", "frames", f"{'frames' if tables.frames is None else 'rigs'}.{tables.suffix} is missing")
    rigs, frames = tables.rigs, tables.frames
    for rig_id, sensors in rigs.items():
        for sensor_type, sensor_id in sensors:
            if sensor_type == CAMERA_SENSOR and sensor_id not in tables.camera_ids:
                fail("rigs", "cameras", f"rig {rig_id} has camera {sensor_id}, which cameras.{tables.suffix} "
                                        "does not hold")
    in_frames: dict[int, int] = {}
    for frame_id, (rig_id, data) in frames.items():
        if rig_id not in rigs:
            fail("frames", "rigs", f"frame {frame_id} belongs to rig {rig_id}, which rigs.{tables.suffix} does not hold")
        for sensor_type, sensor_id, image_id in data:
            if sensor_type != CAMERA_SENSOR:
                continue
            where = f"frame {frame_id} holds image {image_id} of camera {sensor_id}"
            if image_id not in images:
                fail("frames", "images", f"{where}, but images.{tables.suffix} holds no image {image_id}")
            if (CAMERA_SENSOR, sensor_id) not in rigs[rig_id]:
                fail("frames", "rigs", f"{where}, which is not a camera of its rig {rig_id}")
            if tables.image_cameras[images[image_id]] != sensor_id:
                fail("frames", "images", f"{where}, but images.{tables.suffix} gives that image camera "
                                         f"{tables.image_cameras[images[image_id]]}")
            if image_id in in_frames:
                fail("frames", "images", f"image {image_id} is in frames {in_frames[image_id]} and {frame_id}")
            in_frames[image_id] = frame_id
    for k, image_id in enumerate(tables.image_ids):
        if image_id not in in_frames:
            fail("images", "frames", f"image {image_id} ({tables.image_names[k]}) is in no frame of "
                                     f"frames.{tables.suffix}")
