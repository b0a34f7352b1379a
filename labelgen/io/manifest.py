"""Manifests: JSON lines, one sample a line, read without pickle; and the pairs file beside each manifest.

A line: {"name", "image", "depth", "depth_format", "K", "pose", "normals", "segmentation", "source"}, paths
relative to the data root given at run time. The pairs file `<stem>.pairs.jsonl` holds {"i", "j", "overlap"}
(+ "overlap_i", "overlap_j", the two directed overlaps, where an indexer knows they differ).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files.atomic import atomic_open
from ..files.regular import regular_file
from ..output_layout import MANIFEST_FILE
from .depth import DEPTH_FORMATS
from .grid import validate_K, validate_pose
from .jsonfile import parse_json
from .normals import NORMAL_FORMATS
from .segmentation import SEGMENTATION_FORMATS

REQUIRED_KEYS = ("name", "image", "K")
ZIP_MAGIC = b"PK\x03\x04"          # an npz: a scene_info / MegaDepth-1500 index handed in as a manifest
PICKLE_MAGIC = b"\x80"              # a pickle (protocol 2+): LoFTR's scene_info files are pickled dicts
NPZ_HINT = ("index it first: labelgen index megadepth --root ROOT --scene-info FILE --trust-pickle --out M.jsonl, "
            "adding --allow-missing-depth for an evaluation set such as MegaDepth-1500; then pass M.jsonl")
OPTIONAL_KEYS = ("depth", "depth_format", "pose", "normals", "segmentation", "source")


@dataclass(eq=False)
class SampleRecord:
    """One manifest line. K float64 (3, 3) at the image's native size; pose float64 (4, 4) world-to-camera."""

    name: str
    image: str
    K: np.ndarray
    depth: str | None = None
    depth_format: str | None = None
    pose: np.ndarray | None = None
    normals: dict | None = None
    segmentation: dict | None = None
    source: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"name": self.name, "image": self.image, "depth": self.depth, "depth_format": self.depth_format,
                "K": np.asarray(self.K, np.float64).tolist(),
                "pose": None if self.pose is None else np.asarray(self.pose, np.float64).tolist(),
                "normals": self.normals, "segmentation": self.segmentation, "source": self.source}

    def __eq__(self, other) -> bool:
        return isinstance(other, SampleRecord) and self.to_json() == other.to_json()

    @classmethod
    def from_json(cls, data, *, path=None, line: int | None = None) -> SampleRecord:
        """Validate one parsed line; InputError kind "bad_manifest" (or "bad_intrinsics"/"bad_pose") naming
        `path` and `line`."""
        where = f"line {line}: " if line is not None else ""

        def fail(message: str, kind: str = "bad_manifest"):
            raise InputError(where + message, path=path, kind=kind,
                             hint="fix or regenerate the manifest with `labelgen index`")

        if not isinstance(data, dict):
            fail(f"expected a JSON object, got {type(data).__name__}")
        missing = [key for key in REQUIRED_KEYS if key not in data]
        if missing:
            fail(f"missing keys {missing}")
        unknown = sorted(set(data) - set(REQUIRED_KEYS) - set(OPTIONAL_KEYS))
        if unknown:
            fail(f"unknown keys {unknown}; valid keys: {list(REQUIRED_KEYS + OPTIONAL_KEYS)}")
        for key in ("name", "image"):
            if not isinstance(data[key], str) or not data[key]:
                fail(f"{key!r} must be a non-empty string")
        depth, depth_format = data.get("depth"), data.get("depth_format")
        if depth is not None and (not isinstance(depth, str) or depth_format not in DEPTH_FORMATS):
            fail(f"'depth' must be a path string with 'depth_format' one of {list(DEPTH_FORMATS)}")
        _check_entry(data.get("normals"), "normals", {name: (("path",), {}) for name in NORMAL_FORMATS}, fail)
        _check_entry(data.get("segmentation"), "segmentation",
                     {name: (fmt.keys, fmt.settings) for name, fmt in SEGMENTATION_FORMATS.items()}, fail)
        segmentation = data.get("segmentation")
        source = data.get("source") or {}
        if not isinstance(source, dict):
            fail("'source' must be an object")
        try:
            K = validate_K(data["K"], path=path, where=where + "K")
            pose = validate_pose(data.get("pose"), path=path, where=where + "pose")
        except InputError as err:
            raise InputError(err.message, path=path, kind=err.kind, hint=err.hint) from None
        return cls(name=data["name"], image=data["image"], K=K, depth=depth,
                   depth_format=depth_format if depth is not None else None, pose=pose,
                   normals=data.get("normals"), segmentation=segmentation, source=source)


def _check_entry(entry, key: str, formats: dict, fail) -> None:
    """formats: format name -> (its path keys, its settings: name -> (is_valid(value), what a valid value is))."""
    if entry is None:
        return
    if not isinstance(entry, dict) or entry.get("format") not in formats:
        fail(f"{key!r} must be null or an object with 'format' one of {list(formats)}")
    paths, settings = formats[entry["format"]]
    missing = [name for name in (*paths, *settings) if name not in entry]
    if missing:
        fail(f"{key} format {entry['format']!r} needs keys {missing}")
    for name in paths:
        if not isinstance(entry[name], str):
            fail(f"{key} {name!r} must be a path string")
    for name, (is_valid, valid) in settings.items():
        if not is_valid(entry[name]):
            fail(f"{key} {name!r} must be {valid}")


def _starts_with(path: Path, magic: bytes) -> bool:
    with open(path, "rb") as handle:
        return handle.read(len(magic)) == magic


def _read_lines(path: Path, what: str):
    """(line number, parsed JSON) for each non-blank line of a JSON-lines file; InputError on a missing file,
    a folder or bad JSON."""
    if path.is_dir():
        inside = path / MANIFEST_FILE
        raise InputError(f"a {what} is a .jsonl file, not a folder", path=path, kind="not_a_file",
                         hint=f"did you mean {inside}? `labelgen run` keeps the manifest it indexed as "
                              f"OUT/{MANIFEST_FILE}" if inside.is_file() else
                              f"give the .jsonl file: `labelgen run` keeps the manifest it indexed as OUT/{MANIFEST_FILE}, "
                              "`labelgen index` writes it where --out says")
    regular_file(path, what=what, missing_kind="missing_manifest")
    try:
        text = path.read_text(encoding="utf-8-sig")  # -sig: a BOM (Windows editors) is not JSON
    except (OSError, UnicodeDecodeError) as err:
        if isinstance(err, UnicodeDecodeError) and _starts_with(path, ZIP_MAGIC):
            raise InputError(f"a zip archive (an npz scene index?), not a {what} of JSON lines", path=path,
                             kind="bad_manifest", hint=NPZ_HINT) from None
        if isinstance(err, UnicodeDecodeError) and _starts_with(path, PICKLE_MAGIC):
            raise InputError(f"a pickle (a LoFTR scene_info?), not a {what} of JSON lines", path=path,
                             kind="bad_manifest", hint=NPZ_HINT) from None
        raise InputError(f"cannot read: {err}", path=path, kind="bad_manifest") from None
    for number, line in enumerate(text.splitlines(), start=1):
        if line.strip():
            yield number, parse_json(line, path=path, where=f"line {number}", kind="bad_manifest")


def valid_overlap(overlap) -> bool:
    """A pair overlap is a finite fraction in [0, 1]."""
    return isinstance(overlap, (int, float)) and math.isfinite(overlap) and 0.0 <= overlap <= 1.0


def read_manifest(path) -> list[SampleRecord]:
    """All records of a JSON-lines manifest, validated; names must be unique."""
    path = Path(path)
    records, seen = [], {}
    for number, data in _read_lines(path, "manifest"):
        record = SampleRecord.from_json(data, path=path, line=number)
        if record.name in seen:
            raise InputError(f"line {number}: name {record.name!r} already used on line {seen[record.name]}",
                             path=path, kind="bad_manifest", hint="sample names must be unique")
        seen[record.name] = number
        records.append(record)
    return records


def read_pairs(path) -> list[tuple[str, str, float]]:
    """(name_i, name_j, overlap) of each line of a pairs file."""
    path = Path(path)
    pairs = []
    for number, data in _read_lines(path, "pairs file"):
        try:
            i, j, overlap = data["i"], data["j"], float(data["overlap"])
        except (KeyError, TypeError, ValueError):
            raise InputError(f"line {number}: expected {{'i': name, 'j': name, 'overlap': number}}", path=path,
                             kind="bad_manifest") from None
        if not (isinstance(i, str) and isinstance(j, str)):
            raise InputError(f"line {number}: 'i' and 'j' must be sample names", path=path, kind="bad_manifest")
        if not valid_overlap(overlap):
            raise InputError(f"line {number}: overlap {overlap} is not a fraction in [0, 1]", path=path,
                             kind="bad_manifest")
        pairs.append((i, j, overlap))
    return pairs


def _write_lines(path: Path, rows) -> None:
    """Write JSON lines to `path` atomically (labelgen.files.atomic)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "w") as out:
        for row in rows:
            out.write(json.dumps(row) + "\n")


def write_manifest(path, records) -> None:
    _write_lines(Path(path), (record.to_json() for record in records))


def write_pairs(path, pairs, directed: dict | None = None) -> None:
    """One line per pair; "overlap_i", "overlap_j" added where `directed` holds the pair's two directions."""
    directed = directed or {}

    def row(i, j, overlap) -> dict:
        both = directed.get((i, j))
        extra = {} if both is None else {"overlap_i": float(both[0]), "overlap_j": float(both[1])}
        return {"i": i, "j": j, "overlap": float(overlap), **extra}

    _write_lines(Path(path), (row(*pair) for pair in pairs))


def _sibling(manifest_path, suffix: str) -> Path:
    manifest_path = Path(manifest_path)
    name = manifest_path.name
    stem = name.removesuffix(".jsonl")
    return manifest_path.with_name(stem + suffix)


def pairs_path(manifest_path) -> Path:
    """FILE.jsonl -> FILE.pairs.jsonl, the pairs file that belongs to a manifest."""
    return _sibling(manifest_path, ".pairs.jsonl")


def problems_path(manifest_path) -> Path:
    """FILE.jsonl -> FILE.problems.json, the problems `labelgen index` found."""
    return _sibling(manifest_path, ".problems.json")
