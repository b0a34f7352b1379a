"""One table of everything a sample holds (the read contract, docs/labels.md section 7), each field declared once.

The label ops (labelgen.labels.compute_labels), the shard writer and reader (labelgen.shards), the trainer's
views and transforms (labelgen.train.data), the synthetic trainer data and the preview all iterate FIELDS.
Adding a label: write its op (a function of earlier fields and inputs, numpy or torch), give it a LabelOp and a
Field entry here (or `register_field` at run time), and a test. docs/architecture.md walks through it.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .ops.normals import clean_normals, given_normal_valid, normal_valid_from_depth, normals_from_depth
from .ops.semantics import semantic_labels
from .ops.stability import depth_stability

MAP, ATTR, POINTS = "map", "attr", "points"
DERIVED = "derived"


@dataclass(frozen=True)
class LabelOp:
    """A label computation: fn(*[context[name] for name in inputs]) -> one array per output, batched (B, ...)
    numpy arrays (CPU kernels) or torch tensors (on their device). The context holds the inputs depth
    (B, H, W), K (B, 3, 3), classes (B, H, W) uint8, normals (B, H, W, 3) or None, spec (the LabelSpec), and
    every earlier op's outputs. Ops run in the order their first output appears in FIELDS."""

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    fn: Callable


@dataclass(frozen=True)
class Field:
    """One key of a decoded sample.

    dtype, shape: what the reader returns (shape in words; a trailing "x C" is the channel count).
    kind: map (H x W [x C] on the stored grid) | attr (small per-sample value) | points (N x ...).
    storage: the shard encoding that stores it, with its parameters in brackets ("flags[3]": bit 3 of the flags
        byte; labelgen/shards/codecs.py), or "derived": recomputed on read by `op` from stored fields, exactly
        as compute_labels computes it.
    op: the LabelOp that computes it, for labels; None for inputs (image, depth, K, pose) and keypoints.
    fill: maps: the value where a crop or warp leaves the image (invalid / ignore / zero).
    flips_x: a vector map whose x component negates under a horizontal flip.
    resample: maps: "area" (images) or "nearest" (never blend across an edge).
    warp: maps under a homography: "linear", "nearest", or "invalid" (geometry: no meaning, set to fill).
    tensor: the trainer's tensor form: image ((3, H, W) f32 / 255), float, index (int64), mask (bool).
    valid: the mask field saying where it is defined. optional: may be absent (None) in a sample.
    preview: (column title, style) drawn by `labelgen preview`; style one of labelgen.report.preview.STYLES.
    """

    name: str
    dtype: str
    shape: str
    kind: str = MAP
    storage: str = DERIVED
    op: LabelOp | None = None
    fill: object = 0
    flips_x: bool = False
    resample: str = "nearest"
    warp: str = "invalid"
    tensor: str = "float"
    valid: str | None = None
    optional: bool = False
    preview: tuple[str, str] | None = None
    doc: str = ""

    @property
    def channels(self) -> int | None:
        """C of an "H x W x C" map, None for a single-channel map."""
        parts = [p.strip() for p in self.shape.split("x")]
        return int(parts[2]) if len(parts) == 3 else None


def _normals(depth, K, normals):
    return (normals_from_depth(depth, K) if normals is None else clean_normals(normals))[:1]


def _normal_valid(depth, normals):
    """The mask on its own: a run that does not store depth normals (the reader recomputes them) skips them."""
    return (normal_valid_from_depth(depth) if normals is None else given_normal_valid(normals)),


def _semantic(classes):
    return (classes,)


NORMALS = LabelOp(("depth", "K", "normals"), ("normal",), _normals)
NORMAL_VALID = LabelOp(("depth", "normals"), ("normal_valid",), _normal_valid)
SEMANTIC = LabelOp(("classes",), ("semantic",), _semantic)
# the stability mask: modules other than its op and the loss import this name rather than spell it
STABILITY_VALID = "stability_valid"
STABILITY = LabelOp(("depth", "spec"), ("stability", STABILITY_VALID), depth_stability)
SEMANTIC_VECTOR = LabelOp(("semantic", "normal", "normal_valid", "spec"), ("semantic_weight", "sn_vector", "sn_valid"),
                          semantic_labels)

FIELDS: dict[str, Field] = {f.name: f for f in (
    Field("name", "str", "", kind=ATTR, storage="attr", doc="unique within a dataset (scene/image stem)"),
    Field("image", "uint8", "H x W x 3", storage="jpeg_tiles", resample="area", warp="linear", tensor="image",
          preview=("image", "image"),
          doc="RGB; JPEG tiles on disk (quality >= 90), or the source's own bytes as one tile at native size"),
    Field("depth", "float32", "H x W", storage="depth", fill=0.0, doc="lossless, 0 = invalid"),
    Field("K", "float64", "3 x 3", kind=ATTR, storage="attr", doc="intrinsics on the stored grid"),
    Field("pose", "float64", "4 x 4", kind=ATTR, storage="attr", optional=True, doc="world-to-camera"),
    Field("semantic", "uint8", "H x W", storage="flags[0:3]", op=SEMANTIC, fill=255, warp="nearest", tensor="index",
          preview=("reliability", "classes"), doc="{0,1,2,3} or 255 = ignore"),
    Field("normal", "float32", "H x W x 3", storage="normal", op=NORMALS, fill=0.0, flips_x=True,
          valid="normal_valid", preview=("normals", "normals"),
          doc="unit, towards the camera; int8 on disk, or recomputed from depth when computed from it"),
    Field("normal_valid", "bool", "H x W", storage="flags[3]", op=NORMAL_VALID, fill=False, tensor="mask"),
    Field("stability", "float32", "H x W", storage="unit_uint8", op=STABILITY, fill=0.0, valid=STABILITY_VALID,
          preview=("stability s*", "unit"), doc="s* in [eps, 1]; round(255 s*) on disk"),
    Field(STABILITY_VALID, "bool", "H x W", storage="flags[4]", op=STABILITY, fill=False, tensor="mask"),
    Field("semantic_weight", "float32", "H x W", op=SEMANTIC_VECTOR, fill=0.0, warp="nearest",
          doc="class_weights[semantic], 0 for 255"),
    Field("sn_vector", "float32", "H x W x 3", op=SEMANTIC_VECTOR, fill=0.0, flips_x=True, valid="sn_valid",
          preview=("|V*|", "norm"), doc="V* = semantic_weight * normal"),
    Field("sn_valid", "bool", "H x W", op=SEMANTIC_VECTOR, fill=False, tensor="mask",
          doc="normal_valid & (semantic != 255)"),
    Field("keypoints", "float32", "N x 2", kind=POINTS, storage="points", optional=True,
          doc="xy on the stored grid (homographic adaptation), when the keypoints stage ran"),
    Field("keypoint_scores", "float32", "N", kind=POINTS, storage="points", optional=True),
)}


CONTEXT_INPUTS = ("depth", "K", "classes", "normals", "spec")   # what a LabelOp may read besides earlier fields


def register_field(field: Field) -> None:
    """Add a field (a new label) at the end of the table; its op may read the inputs and earlier fields."""
    if field.name in FIELDS:
        raise ValueError(f"field {field.name!r} is already declared")
    unknown = [n for n in (field.op.inputs if field.op else ()) if n not in FIELDS and n not in CONTEXT_INPUTS]
    if unknown:
        raise ValueError(f"field {field.name!r}: its op reads {unknown}, neither inputs nor declared fields")
    FIELDS[field.name] = field


def unregister_field(name: str) -> None:
    """Remove a field added by register_field (tests)."""
    del FIELDS[name]


def map_fields() -> list[Field]:
    """The H x W (x C) fields, in table order."""
    return [f for f in FIELDS.values() if f.kind == MAP]


def label_fields() -> list[Field]:
    """The fields compute_labels returns (those with an op), in table order."""
    return [f for f in FIELDS.values() if f.op is not None]


def stored_label_names() -> tuple[str, ...]:
    """Labels a shard stores (the others are derived on read)."""
    return tuple(f.name for f in label_fields() if f.storage != DERIVED)


def derived_ops(fields) -> list[LabelOp]:
    """The ops of the derived (not stored) fields among `fields`, each once, in table order: the reader runs
    them on the decoded stored fields, the same functions compute_labels runs."""
    ops: list[LabelOp] = []
    for field in fields:
        if field.storage == DERIVED and field.op is not None and field.op not in ops:
            ops.append(field.op)
    return ops


def contract() -> dict[str, tuple[str, str, str]]:
    """name -> (storage, decoded dtype and shape, description): written into every shard's attributes."""
    return {f.name: (f.storage, f"{f.dtype} {f.shape}".strip(), f.doc) for f in FIELDS.values()}
