"""The text files of visual localization, in hloc's and visuallocalization.net's formats: queries with
intrinsics (`name MODEL W H params...`, COLMAP camera models and parameter order), a retrieval list (`query
db_image` a line), poses (`name qw qx qy qz tx ty tz`, world-to-camera: the submission format and the ground
truth), and per-condition query lists (one name a line)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files.atomic import atomic_write
from .colmap_db import pair_lines, unknown_image

QUERIES_HINT = "hloc's queries_with_intrinsics.txt: `name MODEL WIDTH HEIGHT params...` a line"
POSES_HINT = "one `name qw qx qy qz tx ty tz` (world-to-camera) a line"


def _lines(path: Path, what: str, hint: str):
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{what} not found", path=path, kind="missing_input", hint=hint)
    for number, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        fields = line.split("#", 1)[0].split()
        if fields:
            yield number, fields


def read_queries(path: Path) -> dict:
    """name -> pycolmap.Camera of every query; InputError naming the line for an unknown camera model or the
    wrong number of parameters."""
    import pycolmap

    cameras = {}
    for number, fields in _lines(path, "query list", QUERIES_HINT):
        try:
            name, model, width, height, params = fields[0], fields[1], int(fields[2]), int(fields[3]), fields[4:]
            camera = pycolmap.Camera(model=model, width=width, height=height, params=[float(v) for v in params])
        except (IndexError, ValueError, TypeError) as err:
            raise InputError(f"line {number}: not `name MODEL W H params...` ({' '.join(str(err).split())})",
                             path=path, kind="bad_queries", hint=QUERIES_HINT) from None
        if not camera.verify_params() or width < 1 or height < 1:
            raise InputError(f"line {number}: {model} takes {len(camera.params_info.split(','))} parameters "
                             f"({camera.params_info}), got {len(params)}", path=path, kind="bad_queries",
                             hint=QUERIES_HINT)
        cameras[name] = camera
    if not cameras:
        raise InputError("the query list names no query", path=path, kind="bad_queries", hint=QUERIES_HINT)
    return cameras


def read_retrieval(path: Path, db_names) -> dict[str, list[str]]:
    """query -> its retrieved reference images, in file order; InputError naming the line when the second name
    is not a reference image."""
    known, retrieved = set(db_names), {}
    for number, query, db_name in pair_lines(path):
        if db_name not in known:
            raise unknown_image(path, number, [db_name])
        if db_name not in retrieved.setdefault(query, []):
            retrieved[query].append(db_name)
    if not retrieved:
        raise InputError("the retrieval list names no pair", path=path, kind="missing_pairs")
    return retrieved


def pose_matrix(quaternion_wxyz, translation) -> np.ndarray:
    """World-to-camera (4, 4) from a unit quaternion (w, x, y, z) and a translation."""
    import pycolmap

    w, x, y, z = quaternion_wxyz
    pose = np.eye(4)
    pose[:3, :3] = pycolmap.Rotation3d(np.array([x, y, z, w], np.float64)).matrix()
    pose[:3, 3] = translation
    return pose


def read_poses(path: Path) -> dict[str, np.ndarray]:
    """name -> world-to-camera (4, 4) of a poses file (the submission format)."""
    poses = {}
    for number, fields in _lines(path, "poses file", POSES_HINT):
        try:
            values = np.array([float(v) for v in fields[1:]])
        except ValueError:
            values = np.zeros(0)
        if len(values) != 7 or not np.isfinite(values).all() or not np.linalg.norm(values[:4]) > 0:
            raise InputError(f"line {number}: expected a name and 7 finite numbers, the quaternion not zero",
                             path=path, kind="bad_poses", hint=POSES_HINT)
        poses[fields[0]] = pose_matrix(values[:4] / np.linalg.norm(values[:4]), values[4:])
    return poses


def write_poses(path: Path, poses: dict[str, object]) -> None:
    """The submission file: name qw qx qy qz tx ty tz of every pycolmap.Rigid3d cam_from_world."""
    lines = []
    for name, pose in poses.items():
        x, y, z, w = pose.rotation.quat
        lines.append(" ".join([name, *(f"{v:.10g}" for v in (w, x, y, z, *pose.translation))]))
    atomic_write(path, "".join(line + "\n" for line in lines))


def read_condition(spec: str) -> tuple[str, set[str]]:
    """A --condition NAME=FILE: the name and the query names the file lists (first field of each line)."""
    name, sep, file = spec.partition("=")
    if not sep or not name or not file:
        from ..errors import ConfigError

        raise ConfigError(f"--condition {spec}: expected NAME=FILE, e.g. night=night_queries.txt")
    return name, {fields[0] for _, fields in _lines(Path(file), "condition list", "one query name a line")}
