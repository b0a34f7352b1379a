"""Index a user's own folder of images with depth, optional normals, MoGe-2 outputs and segmentations.

    <root>/images/<stem>.jpg|.jpeg|.png
    <root>/depth/<stem>.h5|.npy|.npz|.exr|.png      (h5 dataset "depth"; PNG = 16-bit millimetres)
    <root>/normals/<stem>.npy|.npz|.png             (optional; PNG encoded as MoGe's normal.png)
    <root>/moge/<stem>/                             (optional MoGe-2 folder: depth, mask, normals, fov)
    <root>/segmentation/                            (optional; see SegmentationFolder)
    <root>/cameras.json                             ({stem: {"K": [[...]], "pose": [[...]] optional}})
    <root>/pairs.txt                                (optional; "stem_i stem_j [overlap]" a line)
Files are matched by stem; depth/ and normals/ win over moge/, cameras.json over moge's fov.json.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from ..errors import ConfigError, InputError
from . import moge
from .images import image_size
from .indexing import IMAGE_SUFFIXES, IndexResult, add_checked
from .input_config import InputConfig
from .manifest import SampleRecord
from .segmentation import SegmentationFolder

DEPTH_SUFFIXES = {".h5": "h5", ".npy": "npy", ".npz": "npz", ".exr": "exr", ".png": "png16"}
NORMAL_SUFFIXES = {".npy": "npy", ".npz": "npz", ".png": "png"}


def _first_existing(folder: Path, stem: str, suffixes: dict) -> tuple[Path, str] | None:
    for suffix, fmt in suffixes.items():
        path = folder / f"{stem}{suffix}"
        if path.is_file():
            return path, fmt
    return None


def _read_cameras(root: Path) -> dict:
    path = root / "cameras.json"
    if not path.is_file():
        return {}
    try:
        cameras = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ConfigError(f"{path}: not valid JSON ({err.msg})") from None
    if not isinstance(cameras, dict) or not all(isinstance(v, dict) and "K" in v for v in cameras.values()):
        raise ConfigError(f"{path}: expected {{stem: {{'K': [[3x3]], 'pose': [[4x4]] (optional)}}}}")
    return cameras


def _read_pair_lines(root: Path) -> list[tuple[str, str, float]]:
    path = root / "pairs.txt"
    if not path.is_file():
        return []
    pairs = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        try:
            pairs.append((fields[0], fields[1], float(fields[2]) if len(fields) > 2 else 1.0))
        except (IndexError, ValueError):
            raise ConfigError(f"{path}: line {number}: expected 'stem_i stem_j [overlap]'") from None
    return pairs


def _record(root: Path, image: Path, cameras: dict, segmentation: SegmentationFolder) -> SampleRecord:
    stem = image.stem
    moge_dir = root / "moge" / stem

    def rel(path: Path) -> str:
        return path.relative_to(root).as_posix()

    depth = _first_existing(root / "depth", stem, DEPTH_SUFFIXES)
    if depth is None and (moge_dir / moge.DEPTH_FILE).is_file():
        depth = moge_dir, "moge"
    normals = _first_existing(root / "normals", stem, NORMAL_SUFFIXES)
    if normals is None and (moge_dir / moge.NORMAL_FILE).is_file():
        normals = moge_dir, "moge"
    camera = cameras.get(stem, {})
    K = camera.get("K")
    if K is None and (moge_dir / moge.FOV_FILE).is_file():
        K = moge.read_fov_K(moge_dir, image_size(image))
    return SampleRecord(
        name=stem, image=rel(image), K=K, depth=None if depth is None else rel(depth[0]),
        depth_format=None if depth is None else depth[1], pose=camera.get("pose"),
        normals=None if normals is None else {"format": normals[1], "path": rel(normals[0])},
        segmentation=segmentation.entry(stem), source={"folder": rel(image.parent)})


def index_folder(root, *, seg_index_base: int | None = None) -> IndexResult:
    """Index `root` laid out as in this module's docstring into records, pairs and problems."""
    root = Path(root)
    images_dir = root / "images"
    if not images_dir.is_dir():
        raise ConfigError(f"no images/ folder under {root}", hint="see `labelgen index folder --help` for the layout")
    cameras = _read_cameras(root)
    segmentation = SegmentationFolder(root / "segmentation", root, seg_index_base)
    result, seen = IndexResult(), set()
    for image in sorted(images_dir.iterdir()):
        if image.suffix.lower() not in IMAGE_SUFFIXES:
            continue
        if image.stem in seen:
            result.add_problem(InputError(f"another image is also named {image.stem}; the first is kept",
                                          path=image, kind="duplicate_image"), image.stem)
            continue
        seen.add(image.stem)
        try:
            record = _record(root, image, cameras, segmentation)
        except InputError as err:
            result.add_problem(err, image.stem)
            continue
        add_checked(result, root, record)
    result.pairs = _read_pair_lines(root)
    result.keep_pairs_between_records()
    return result


@dataclass(frozen=True)
class FolderInput(InputConfig):
    """input.* of kind folder (the layout in this module's docstring)."""

    seg_index_base: Literal[0, 1] | None = None   # semantic-PNG convention: 1 (ADE, 0 = void) or 0


def index_folder_input(cfg: FolderInput, out_dir: Path) -> tuple[Path, IndexResult]:
    root = Path(cfg.root)
    return root, index_folder(root, seg_index_base=cfg.seg_index_base)
