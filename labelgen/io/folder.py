"""Index a user's own folder of images with depth, optional normals, MoGe-2 outputs and segmentations.

    <root>/images/<stem>.jpg|.jpeg|.png
    <root>/depth/<stem>.h5|.npy|.npz|.exr|.png      (h5 dataset "depth"; PNG = 16-bit millimetres)
    <root>/normals/<stem>.npy|.npz|.png             (optional; PNG encoded as MoGe's normal.png)
    <root>/moge/<stem>/                             (optional MoGe-2 folder: depth, mask, normals, fov)
    <root>/segmentation/                            (optional; see SegmentationFolder)
    <root>/cameras.json                             ({stem: {"K": [[...]], "pose": [[...]] optional}})
    <root>/pairs.txt                                (optional; "stem_i stem_j [overlap]" a line, a name with
                                                     spaces in double quotes)
Files are matched by stem; depth/ and normals/ win over moge/, cameras.json over moge's fov.json.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from ..errors import ConfigError, InputError
from . import moge
from .depth import DEPTH_FORMATS
from .images import image_size
from .indexing import IMAGE_SUFFIXES, IndexResult, add_checked
from .input_section import InputConfig
from .jsonfile import read_json
from .manifest import SampleRecord
from .normals import NORMAL_FORMATS
from .policy import InputPolicy, applied, input_file
from .segmentation import SegmentationFolder

CAMERAS_FILE = "cameras.json"
CAMERAS_HINT = 'expected {stem: {"K": [[3x3]], "pose": [[4x4]] (optional)}}'
PAIRS_FILE = "pairs.txt"
PAIR_FIELD = re.compile(r'"([^"]*)"(?=\s|$)|(\S+)')


def _suffixes(formats: dict) -> dict[str, str]:
    """suffix -> format name of the formats a folder finds by suffix (DEPTH_FORMATS, NORMAL_FORMATS), in order."""
    return {fmt.suffix: name for name, fmt in formats.items() if fmt.suffix}


def _first_existing(folder: Path, stem: str, suffixes: dict) -> tuple[Path, str] | None:
    for suffix, fmt in suffixes.items():
        path = folder / f"{stem}{suffix}"
        if path.exists():  # a FIFO or folder by that name is found too, and refused by the checks
            return path, fmt
    return None


def _read_cameras(root: Path) -> dict:
    """cameras.json as {stem: entry}; entries are checked per stem (_camera), so one bad entry costs one sample."""
    path = root / CAMERAS_FILE
    if not os.path.lexists(path):
        return {}
    cameras = read_json(path, what=CAMERAS_FILE, kind="bad_cameras", missing_kind="bad_cameras", error=ConfigError,
                        hint=CAMERAS_HINT)
    if not isinstance(cameras, dict):
        raise ConfigError(f"expected an object {{stem: camera}}, got {type(cameras).__name__}", path=path,
                          kind="bad_cameras", hint=CAMERAS_HINT)
    return cameras


def _camera(cameras: dict, stem: str, root: Path) -> dict:
    entry = cameras.get(stem, {})
    if not isinstance(entry, dict):
        raise InputError(f"entry {stem!r} is a {type(entry).__name__}, not an object", path=root / CAMERAS_FILE,
                         kind="bad_intrinsics", hint=CAMERAS_HINT)
    return entry


def _pair_fields(line: str) -> list[str]:
    """Whitespace-separated fields; a field may be double-quoted to hold spaces ("my image")."""
    return [quoted or plain for quoted, plain in PAIR_FIELD.findall(line)]


def _read_pair_lines(root: Path) -> list[tuple[str, str, float]]:
    path = root / PAIRS_FILE
    if not os.path.lexists(path):
        return []
    input_file(path, what=PAIRS_FILE, missing_kind="bad_pairs")
    try:
        text = path.read_text(encoding="utf-8-sig")  # -sig: a BOM (Windows editors) is not a pair
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"cannot read {PAIRS_FILE}: {err}", path=path, kind="bad_pairs") from None
    pairs = []
    for number, line in enumerate(text.splitlines(), start=1):
        fields = _pair_fields(line)
        if not fields or fields[0].startswith("#"):
            continue
        try:
            pairs.append((fields[0], fields[1], float(fields[2]) if len(fields) > 2 else 1.0))
        except (IndexError, ValueError):
            raise ConfigError(f"line {number}: expected 'stem_i stem_j [overlap]'", path=path,
                              hint='write a name with spaces in double quotes: "my image" other 0.5') from None
    return pairs


def _record(root: Path, image: Path, cameras: dict, segmentation: SegmentationFolder) -> SampleRecord:
    stem = image.stem
    moge_dir = root / "moge" / stem

    def rel(path: Path) -> str:
        return path.relative_to(root).as_posix()

    depth = _first_existing(root / "depth", stem, _suffixes(DEPTH_FORMATS))
    if depth is None and (moge_dir / moge.DEPTH_FILE).is_file():
        depth = moge_dir, "moge"
    normals = _first_existing(root / "normals", stem, _suffixes(NORMAL_FORMATS))
    if normals is None and (moge_dir / moge.NORMAL_FILE).is_file():
        normals = moge_dir, "moge"
    camera = _camera(cameras, stem, root)
    K, K_file = camera.get("K"), CAMERAS_FILE
    if K is None and (moge_dir / moge.FOV_FILE).is_file():
        K, K_file = moge.read_fov_K(moge_dir, image_size(image)), rel(moge_dir / moge.FOV_FILE)
    return SampleRecord(
        name=stem, image=rel(image), K=K, depth=None if depth is None else rel(depth[0]),
        depth_format=None if depth is None else depth[1], pose=camera.get("pose"),
        normals=None if normals is None else {"format": normals[1], "path": rel(normals[0])},
        segmentation=segmentation.entry(stem),
        source={"folder": rel(image.parent), **({"K": K_file} if K is not None else {})})


def index_folder(root, *, seg_index_base: int | None = None, policy: InputPolicy | None = None) -> IndexResult:
    """Index `root` laid out as in this module's docstring into records, pairs and problems. Files must be
    regular files inside root within policy's pixel limit (labelgen.io.policy; default InputPolicy())."""
    with applied(policy, root):
        return _index_folder(Path(root), seg_index_base)


def _index_folder(root: Path, seg_index_base: int | None) -> IndexResult:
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
    return root, index_folder(root, seg_index_base=cfg.seg_index_base, policy=cfg.policy())
