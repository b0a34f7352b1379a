"""ODISE-style segmentations (docs/formats.md section 5) -> reliability classes on the image grid.

The manifest's "segmentation" entry picks the format; paths are relative to the data root:
  {"format": "coco_panoptic", "path": PNG, "json": JSON}
      panopticapi PNG, segment id = R + 256 G + 256^2 B; the JSON's `annotations` entry whose `file_name`
      is the PNG's file name gives `segments_info` (id -> category_id), `categories` gives id -> name.
  {"format": "detectron2", "path": NPZ, "vocabulary": TXT}
      `panoptic_seg` (int H x W) and `segments_info` (a JSON string; an object array only with
      trust_pickle=True, since unpickling can run code), category_id = 0-based vocabulary line.
  {"format": "semantic", "path": PNG, "vocabulary": TXT, "index_base": 0 | 1}
      class-index PNG (grayscale, 16-bit or palette). index_base 1 (ADE20K SceneParsing): 0 = void,
      k = vocabulary line k - 1. index_base 0 (mmsegmentation / detectron2): k = line k, 255 = void.
Segment id 0 is void. Void pixels get class 255; names no taxonomy rule resolves get `unknown_class`
and are reported in `unmapped` with their pixel counts. The label map is resampled to the image grid
by nearest neighbour (labelgen.io.grid, the same sampling as depth and normals).
"""
from __future__ import annotations

import functools
import json
import zipfile
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from PIL import Image, UnidentifiedImageError

from ..errors import ConfigError, InputError, ShapeError
from ..spec import IGNORE_CLASS
from ..taxonomy.vocabulary import read_vocabulary
from .arrays import ZIP_MAGIC, array_header, grid_shape
from .grid import resample_to_grid
from .images import decode_image, image_size
from .jsonfile import read_json
from .policy import check_pixels, input_file

VOCABULARY_FILE = "vocabulary.txt"


@dataclass(frozen=True)
class SegmentationResult:
    """classes: (H, W) uint8 in {0, 1, 2, 3, 255} on the image grid; unmapped: name -> pixel count."""

    classes: np.ndarray
    unmapped: dict[str, int]


@dataclass(frozen=True)
class _Labels:
    """A decoded label map: ids (h, w) int64, id -> category name, the void id, and how to report an id
    that is neither void nor named."""

    ids: np.ndarray
    names: dict[int, str]
    void: int
    path: Path
    missing_kind: str
    missing_hint: str


def read_segmentation(seg: dict, root, image_hw: tuple[int, int], taxonomy, unknown_class: int, *,
                      trust_pickle: bool = False) -> SegmentationResult:
    """Classes of the segmentation entry `seg` (module docstring) on the (H, W) image grid.

    Raises InputError (kinds: missing_segmentation, unreadable_segmentation, bad_segmentation_json,
    missing_annotation, unknown_segment, unknown_category, vocabulary_length, bad_vocabulary,
    untrusted_pickle, aspect_mismatch, bad_segmentation_entry) naming the offending file.
    """
    root = Path(root)
    fmt = seg.get("format") if isinstance(seg, dict) else None
    if fmt not in SEGMENTATION_FORMATS:
        raise InputError(f"segmentation format {fmt!r} is not one of {list(SEGMENTATION_FORMATS)}",
                         kind="bad_segmentation_entry",
                         hint="see docs/formats.md section 5 for the three accepted layouts")
    try:
        labels = SEGMENTATION_FORMATS[fmt].read(seg, root, trust_pickle=trust_pickle)
    except KeyError as err:
        raise InputError(f"segmentation entry {seg} lacks key {err}", path=seg.get("path"),
                         kind="bad_segmentation_entry", hint="see docs/formats.md section 5 for each format's keys") from None
    return _classify(labels, image_hw, taxonomy, unknown_class)


# --- common -------------------------------------------------------------------------------------------
def _classify(labels: _Labels, image_hw, taxonomy, unknown_class: int) -> SegmentationResult:
    uniq, index = _compact(labels.ids)
    missing = [int(u) for u in uniq if u != labels.void and int(u) not in labels.names]
    if missing:
        raise InputError(f"label ids {missing[:10]} in the map have no category", path=labels.path,
                         kind=labels.missing_kind, hint=labels.missing_hint)
    index = resample_to_grid(index, tuple(image_hw), path=labels.path, what="segmentation")
    names = [None if u == labels.void else labels.names[int(u)] for u in uniq]
    lut = np.array([IGNORE_CLASS if n is None else taxonomy.classify(n, unknown_class) for n in names], np.uint8)
    counts = np.bincount(index.ravel(), minlength=len(uniq))
    unmapped: dict[str, int] = defaultdict(int)
    for name, count in zip(names, counts):
        if name is not None and count and taxonomy.lookup(name) is None:
            unmapped[name] += int(count)
    return SegmentationResult(lut[index], dict(unmapped))


def _compact(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted unique ids (K,) and each pixel's position in them, (h, w) int32.

    Label maps are piecewise constant, so the unique ids are found among the first pixel of each run
    along the rows (a short list) and located by binary search; other maps fall back to a full sort.
    """
    starts = np.concatenate([ids[:, 0], ids[:, 1:][ids[:, 1:] != ids[:, :-1]]])
    if starts.size * 4 > ids.size:
        uniq, inverse = np.unique(ids, return_inverse=True)
        return uniq, inverse.reshape(ids.shape).astype(np.int32)
    uniq = np.unique(starts)
    return uniq, np.searchsorted(uniq, ids).astype(np.int32)


def _existing(path: Path, what: str) -> Path:
    return input_file(path, what=what, missing_kind="missing_segmentation",
                      hint="check the data root and the manifest's segmentation paths")


def _decode_png(path: Path, flags: int, what: str) -> np.ndarray:
    return decode_image(path, flags, what=what, missing_kind="missing_segmentation",
                        unreadable_kind="unreadable_segmentation")


def _unreadable(path: Path, message: str, hint: str | None = None) -> InputError:
    return InputError(message, path=path, kind="unreadable_segmentation", hint=hint)


def _label_map(array: np.ndarray, path: Path, what: str) -> np.ndarray:
    if array.ndim != 2 or array.size == 0 or not np.issubdtype(array.dtype, np.integer):
        raise ShapeError(f"{what} must be a non-empty 2-D integer array, got {array.dtype} {array.shape}",
                         path=path, kind="bad_shape")
    return array.astype(np.int64)


# --- COCO panoptic ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _CocoPanoptic:
    annotations: dict[str, list[list[dict]]]   # PNG file name -> segments_info of each annotation naming it
    categories: dict[int, str]
    broken: dict[str | None, list[str]]          # PNG file name (None: none readable) -> its malformed entries


def _read_coco_panoptic(seg: dict, root: Path, **_) -> _Labels:
    png = _existing(root / seg["path"], "panoptic PNG")
    json_path = _existing(root / seg["json"], "panoptic JSON")
    bgr = _decode_png(png, cv2.IMREAD_UNCHANGED, "panoptic PNG")
    if bgr.dtype != np.uint8 or bgr.ndim != 3 or bgr.shape[2] not in (3, 4):
        raise _unreadable(png, f"panoptic PNG must be 8-bit RGB, got {bgr.dtype} {bgr.shape}",
                          hint="COCO panoptic PNGs encode id = R + 256 G + 256^2 B")
    ids = bgr[..., 2].astype(np.int32)  # int32 holds 24-bit ids; int64 maps cost 2x the memory traffic
    ids |= bgr[..., 1].astype(np.int32) << 8
    ids |= bgr[..., 0].astype(np.int32) << 16

    stat = json_path.stat()
    coco = _coco_panoptic_json(str(json_path.resolve()), stat.st_mtime_ns, stat.st_size)
    if coco.broken.get(png.name):
        raise InputError(f"the annotation of {png.name} is malformed: {'; '.join(coco.broken[png.name][:3])}",
                         path=json_path, kind="bad_segmentation_json",
                         hint="segments_info entries need integer id and category_id")
    matches = coco.annotations.get(png.name, [])
    if len(matches) != 1:
        unnamed = coco.broken.get(None, [])
        raise InputError(f"{len(matches)} annotations have file_name {png.name!r} (need exactly one)"
                         + (f"; {len(unnamed)} annotation(s) have no readable file_name, e.g. {unnamed[0]}"
                            if unnamed else ""),
                         path=json_path, kind="missing_annotation",
                         hint="the JSON must list this PNG once under annotations[*].file_name")
    names = {}
    for segment in matches[0]:
        category = segment["category_id"]
        if category not in coco.categories:
            raise InputError(f"annotations[{segment['annotation']}] ({png.name}): segment {segment['id']} has "
                             f"category_id {category}, absent from categories", path=json_path,
                             kind="unknown_category")
        names[segment["id"]] = coco.categories[category]
    return _Labels(ids, names, 0, png, "unknown_segment",
                   f"the PNG holds segment ids missing from segments_info of {png.name} in {json_path.name}")


def whole_number(value) -> int:
    """An id from a JSON or npz: an integer, or a float or string that is one (3.0, "3"); ValueError for 1.5,
    which int() would silently make 1 (another segment's class), and TypeError for a bool."""
    if isinstance(value, bool) or not isinstance(value, (int, float, str, np.integer, np.floating)):
        raise TypeError(f"{value!r} is not an integer id")
    if isinstance(value, (int, np.integer)):
        return int(value)
    number = float(value)
    if not number.is_integer():   # 1.5, nan, inf
        raise ValueError(f"{value!r} is not an integer id")
    return int(number)


def _panoptic_segments(annotation, number: int) -> list[dict]:
    """segments_info of annotations[number] as [{"id", "category_id", "annotation"}]; TypeError or ValueError
    naming the entry that is not an object with integer id and category_id."""
    if not isinstance(annotation, dict) or not isinstance(annotation.get("segments_info"), list):
        raise TypeError(f"annotations[{number}] lacks a segments_info list")
    segments = []
    for k, segment in enumerate(annotation["segments_info"]):
        try:
            segments.append({"id": whole_number(segment["id"]), "category_id": whole_number(segment["category_id"]),
                             "annotation": number})
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"annotations[{number}].segments_info[{k}]: {type(err).__name__} {err} in "
                             f"{json.dumps(segment)[:80]}") from None
    return segments


@functools.lru_cache(maxsize=4)
def _coco_panoptic_json(path: str, mtime_ns: int, size: int) -> _CocoPanoptic:
    """Parsed panoptic JSON, cached: thousands of PNGs share one file. (mtime, size) key out stale copies.
    A malformed annotation fails only the PNG it names (recorded in `broken`), not the whole file."""
    data = read_json(path, what="panoptic JSON", kind="bad_segmentation_json", missing_kind="missing_segmentation")
    try:
        categories = {whole_number(c["id"]): str(c["name"]) for c in data["categories"]}
        entries = data["annotations"]
        if not isinstance(entries, list):
            raise TypeError("'annotations' is not a list")
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"panoptic JSON lacks or mistypes {err}", path=path, kind="bad_segmentation_json",
                         hint="needs categories[*].{id,name} and annotations[*].{file_name,segments_info[*].{id,"
                              "category_id}}") from None
    annotations, broken = defaultdict(list), defaultdict(list)
    for number, annotation in enumerate(entries):
        file_name = annotation.get("file_name") if isinstance(annotation, dict) else None
        key = Path(file_name).name if isinstance(file_name, str) else None
        try:
            segments = _panoptic_segments(annotation, number)
        except (TypeError, ValueError) as err:
            broken[key].append(str(err))
            continue
        if key is None:
            broken[None].append(f"annotations[{number}]")
        else:
            annotations[key].append(segments)
    return _CocoPanoptic(dict(annotations), categories, dict(broken))


# --- detectron2 npz -----------------------------------------------------------------------------------
def _read_detectron2(seg: dict, root: Path, *, trust_pickle: bool) -> _Labels:
    npz = _existing(root / seg["path"], "detectron2 npz")
    vocabulary = read_vocabulary(_existing(root / seg["vocabulary"], "vocabulary"))
    with open(npz, "rb") as f:
        if f.read(4) != ZIP_MAGIC:   # else np.load would try to unpickle it, or blame pickling
            raise _unreadable(npz, "not an npz (zip) file", hint="write it with np.savez or np.savez_compressed")
    _, shape, _ = array_header(npz, names=("panoptic_seg",), what="segmentation")
    check_pixels(grid_shape(shape), path=npz, what="panoptic_seg")
    try:
        with np.load(npz, allow_pickle=trust_pickle) as data:
            missing = [k for k in ("panoptic_seg", "segments_info") if k not in data.files]
            if missing:
                raise _unreadable(npz, f"npz lacks {missing} (has {data.files})",
                                  hint="save panoptic_seg and segments_info (a JSON string)")
            ids = _label_map(data["panoptic_seg"], npz, "panoptic_seg")
            info = data["segments_info"]
    except ValueError as err:
        if "allow_pickle" in str(err):
            raise InputError("the npz holds a pickled object array", path=npz, kind="untrusted_pickle",
                             hint="re-save it as a JSON string (np.savez(..., segments_info=json.dumps(info))), "
                                  "or pass trust_pickle=True for files you made yourself") from None
        raise _unreadable(npz, f"npz could not be read: {err}") from None
    except (OSError, EOFError, zipfile.BadZipFile) as err:
        raise _unreadable(npz, f"npz could not be read: {err}") from None
    names = {}
    for segment in _segments_info(info, npz):
        category = segment["category_id"]
        if not 0 <= category < len(vocabulary):
            raise InputError(f"segment {segment['id']} has category_id {category}, outside the "
                             f"{len(vocabulary)}-entry vocabulary", path=npz, kind="unknown_category",
                             hint=f"category_id indexes the lines of {seg['vocabulary']} from 0")
        names[segment["id"]] = vocabulary[category]
    return _Labels(ids, names, 0, npz, "unknown_segment", "panoptic_seg holds ids missing from segments_info")


def _segments_info(info: np.ndarray, path: Path) -> list[dict]:
    value = info.item() if info.ndim == 0 else info.tolist()
    if isinstance(value, bytes):
        value = value.decode("utf-8")
    try:
        if isinstance(value, str):
            value = json.loads(value)
        return [{"id": whole_number(s["id"]), "category_id": whole_number(s["category_id"])} for s in value]
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        raise _unreadable(path, f"segments_info is not a list of {{id, category_id}}: {err}") from None


# --- semantic index map -------------------------------------------------------------------------------
def _read_semantic(seg: dict, root: Path, **_) -> _Labels:
    png = _existing(root / seg["path"], "semantic label PNG")
    vocabulary = read_vocabulary(_existing(root / seg["vocabulary"], "vocabulary"))
    base = seg["index_base"]
    if base not in (0, 1):
        raise InputError(f"index_base must be 0 or 1, got {base!r}", path=png, kind="bad_segmentation_entry",
                         hint="1: ADE20K SceneParsing (0 = void); 0: mmsegmentation/detectron2 (255 = void)")
    try:
        size = image_size(png)
    except InputError as err:
        raise _unreadable(png, f"label PNG could not be decoded: {err.message}") from None
    check_pixels(size, path=png, what="semantic label PNG")
    try:
        with Image.open(png) as image:
            array = np.array(image)   # palette PNGs give their indices, not colours
    except (OSError, UnidentifiedImageError) as err:
        raise _unreadable(png, f"label PNG could not be decoded: {err}") from None
    if array.ndim == 3 and (array == array[..., :1]).all():
        array = array[..., 0]         # grey stored as RGB
    if array.ndim != 2:
        raise _unreadable(png, f"label PNG holds colours {array.shape}, not class indices",
                          hint="save the class index map (grayscale, 16-bit or palette PNG)")
    ids = _label_map(array, png, "semantic label map")
    void = 0 if base == 1 else IGNORE_CLASS
    names = {k + base: name for k, name in enumerate(vocabulary) if k + base != void}
    return _Labels(ids, names, void, png, "vocabulary_length",
                   f"indices exceed the {len(vocabulary)}-entry vocabulary {seg['vocabulary']} "
                   f"(index_base {base}): wrong vocabulary or index_base")


# --- the formats: manifest keys, detection in a folder, reader ------------------------------------------
class SegmentationFolder:
    """Finds the segmentation of each image stem in one folder, in the format the folder's files reveal
    (each format's `detect`, tried in SEGMENTATION_FORMATS order). Folder-level facts the formats share:
    its one panoptic JSON, its vocabulary.txt, the semantic-PNG index base given by the user.
    Files are found with exists(), not is_file(): a FIFO or folder by a detected name becomes an entry that
    the index's checks refuse (not_a_file) instead of being silently ignored."""

    def __init__(self, folder: Path, root: Path, index_base: int | None = None):
        self.folder, self.root, self.index_base = folder, root, index_base
        jsons = sorted(folder.glob("*.json")) if folder.is_dir() else []
        if len(jsons) > 1:
            raise ConfigError(f"{folder}: found {len(jsons)} JSON files; a COCO-panoptic folder holds exactly one",
                              hint="keep one panoptic JSON (annotations + categories) per folder")
        self.panoptic_json = jsons[0] if jsons else None
        vocabulary = folder / VOCABULARY_FILE
        self.vocabulary = vocabulary if vocabulary.exists() else None

    def rel(self, path: Path) -> str:
        return str(path.relative_to(self.root))

    def entry(self, stem: str) -> dict | None:
        """The manifest segmentation entry for `stem`, or None when the folder has nothing for it."""
        for name, fmt in SEGMENTATION_FORMATS.items():
            found = fmt.detect(self, stem)
            if found is not None:
                return {"format": name, **found}
        return None


def _detect_coco_panoptic(folder: SegmentationFolder, stem: str) -> dict | None:
    png = folder.folder / f"{stem}.png"
    if folder.panoptic_json is None or not png.exists():
        return None
    return {"path": folder.rel(png), "json": folder.rel(folder.panoptic_json)}


def _detect_detectron2(folder: SegmentationFolder, stem: str) -> dict | None:
    npz = folder.folder / f"{stem}.npz"
    if folder.vocabulary is None or not npz.exists():
        return None
    return {"path": folder.rel(npz), "vocabulary": folder.rel(folder.vocabulary)}


def _detect_semantic(folder: SegmentationFolder, stem: str) -> dict | None:
    png = folder.folder / f"{stem}.png"
    if folder.vocabulary is None or not png.exists():
        return None
    if folder.index_base not in (0, 1):
        raise ConfigError("semantic label PNGs need their index base", path=folder.folder,
                          hint="1 for ADE20K SceneParsing PNGs (0 = void), 0 for mmsegmentation/detectron2 "
                               "predictions; labelgen run: --set input.seg_index_base=1; labelgen index megadepth or "
                               "folder: --seg-index-base 1")
    return {"path": folder.rel(png), "vocabulary": folder.rel(folder.vocabulary), "index_base": folder.index_base}


@dataclass(frozen=True)
class SegmentationFormat:
    """One segmentation format. keys: the paths its manifest entry holds besides "format"; detect: its entry
    for an image stem in a SegmentationFolder, or None; read: (entry, root, trust_pickle=) -> decoded labels;
    settings: its entry's other keys, name -> (is_valid(value), what a valid value is)."""

    keys: tuple[str, ...]
    detect: Callable[[SegmentationFolder, str], dict | None]
    read: Callable[..., _Labels]
    settings: dict[str, tuple[Callable[[object], bool], str]] = field(default_factory=dict)


# detection order matters: a folder with one JSON is panoptic even when it also holds a vocabulary
SEGMENTATION_FORMATS = {
    "coco_panoptic": SegmentationFormat(("path", "json"), _detect_coco_panoptic, _read_coco_panoptic),
    "detectron2": SegmentationFormat(("path", "vocabulary"), _detect_detectron2, _read_detectron2),
    "semantic": SegmentationFormat(("path", "vocabulary"), _detect_semantic, _read_semantic,
                                   {"index_base": (lambda base: base in (0, 1),
                                                   "0 or 1 (ADE20K SceneParsing PNGs: 1, 0 = void)")}),
}


def classify_label_map(ids: np.ndarray, names: dict[int, str], image_hw: tuple[int, int], taxonomy,
                       unknown_class: int, *, path) -> SegmentationResult:
    """Classes of an in-memory segment-id map (h, w) (0 = void) with its id -> category-name table, mapped
    through the taxonomy exactly as the files above are (a segmentation teacher's output); `path` names the
    image in errors."""
    return _classify(_Labels(np.asarray(ids, np.int64), names, 0, Path(path or "."), "unknown_segment",
                             "the teacher's segment map holds ids its segments do not name"),
                     image_hw, taxonomy, unknown_class)
