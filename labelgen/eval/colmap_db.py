"""A COLMAP database written through pycolmap from labelgen's features and matches, hloc's pair lists, and
COLMAP's two-view verification of the matches. COLMAP puts pixel centres at +0.5 (the top-left corner of the
image is 0, 0); labelgen's keypoints have pixel centres at integers, on the grid they were detected on."""
from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files.atomic import atomic_write
from ..ops.camera import grid_points
from .feature_layout import grids

DATABASE_FILE, PAIRS_FILE = "database.db", "pairs.txt"
VERIFY_PX = 4.0  # COLMAP's two-view verification threshold
RANSAC_SEED = 0  # COLMAP's RANSAC seeded, so a rerun gives the same model (threading aside)


@contextlib.contextmanager
def quiet_colmap():
    """COLMAP's log at warnings and errors only while inside (its INFO lines would drown the table)."""
    import pycolmap

    level = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = 1
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = level


def colmap_keypoints(features: dict) -> np.ndarray:
    """(N, 2) float32 keypoints of `features` on the stored image's grid, in COLMAP's convention (+0.5)."""
    native_hw, grid_hw = grids(features)
    return (grid_points(features["keypoints"], grid_hw, native_hw) + 0.5).astype(np.float32)


PAIRS_HINT = "hloc's format: one `name0 name1` pair a line"


def pair_lines(path: Path):
    """(line number, name0, name1) of every pair line of an hloc pair list (blank lines and # comments
    skipped); InputError for a missing file or a line without exactly two names."""
    path = Path(path)
    if not path.is_file():
        raise InputError("pair list not found", path=path, kind="missing_pairs", hint=PAIRS_HINT)
    for number, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        if len(fields) != 2:
            raise InputError(f"line {number}: expected `name0 name1`, got {len(fields)} field(s)", path=path,
                             kind="bad_pairs", hint=PAIRS_HINT)
        yield number, fields[0], fields[1]


def unknown_image(path: Path, number: int, names: list[str]) -> InputError:
    return InputError(f"line {number}: unknown image {', '.join(names)}", path=path, kind="unknown_image",
                      hint="pairs must name images of the evaluated set, by their path under the image root")


def read_pair_list(path: Path, names) -> list[tuple[str, str]]:
    """hloc's pair list as name pairs, each unordered pair once and in file order (a pair of an image with
    itself dropped). InputError naming the line for a malformed line or an image not in `names`."""
    known, pairs, seen = set(names), [], set()
    for number, name0, name1 in pair_lines(path):
        unknown = [name for name in (name0, name1) if name not in known]
        if unknown:
            raise unknown_image(path, number, unknown)
        key = tuple(sorted((name0, name1)))
        if name0 != name1 and key not in seen:
            seen.add(key)
            pairs.append((name0, name1))
    if not pairs:
        raise InputError("the pair list names no pair of two different images", path=path, kind="missing_pairs")
    return pairs


def exhaustive_pairs(names: list[str]) -> list[tuple[str, str]]:
    return [(a, b) for k, a in enumerate(names) for b in names[k + 1:]]


def write_pair_list(path: Path, pairs: list[tuple[str, str]]) -> None:
    atomic_write(path, "".join(f"{a} {b}\n" for a, b in pairs))


def write_database(path: Path, model, keypoints: dict[str, np.ndarray],
                   matches: dict[tuple[str, str], np.ndarray]) -> dict[str, int]:
    """A fresh COLMAP database at `path` (an old one, e.g. a run's interrupted write, is replaced) holding
    `model`'s cameras, rigs, frames and images (their ids kept), each image's keypoints (name -> (N, 2) COLMAP
    pixels; images without any get none) and the raw matches (name pair -> (K, 2) indices). Returns name -> id."""
    import pycolmap

    path = Path(path)
    for stale in (path, Path(f"{path}-wal"), Path(f"{path}-shm")):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(stale)
    path.parent.mkdir(parents=True, exist_ok=True)
    ids = {image.name: image.image_id for image in model.images.values()}
    with pycolmap.Database.open(str(path)) as db:
        for camera in model.cameras.values():
            db.write_camera(camera, use_camera_id=True)
        for rig in model.rigs.values():
            db.write_rig(rig, use_rig_id=True)
        for frame in model.frames.values():
            db.write_frame(frame, use_frame_id=True)
        for image in model.images.values():
            db.write_image(image, use_image_id=True)
            db.write_keypoints(image.image_id, keypoints.get(image.name, np.zeros((0, 2), np.float32)))
        for (name0, name1), pair_matches in matches.items():
            db.write_matches(ids[name0], ids[name1], np.asarray(pair_matches, np.uint32).reshape(-1, 2))
    return ids


def verify_matches(database: Path, pairs_file: Path, max_error_px: float) -> None:
    """COLMAP's two-view geometric verification of the pairs in `pairs_file` (RANSAC at `max_error_px`)."""
    import pycolmap

    options = pycolmap.TwoViewGeometryOptions()
    options.ransac.max_error = max_error_px
    options.ransac.random_seed = RANSAC_SEED
    pycolmap.verify_matches(str(database), str(pairs_file), options)


def inlier_counts(database: Path, ids: dict[str, int], pairs: list[tuple[str, str]]) -> list[int]:
    """Verified (inlier) matches of every pair, 0 where verification found no geometry."""
    import pycolmap

    with pycolmap.Database.open(str(database)) as db:
        return [db.read_two_view_geometry(ids[a], ids[b]).inlier_matches.shape[0]
                if db.exists_two_view_geometry(ids[a], ids[b]) else 0 for a, b in pairs]
