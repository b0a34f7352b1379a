"""Preview contact sheet: one row per sample, one column per label, drawn with matplotlib (Agg, no pyplot).

Columns: image | reliability (4 classes, fixed colours, legend) | normals (MoGe colouring) | stability s*
(colour bar) | |V*| (colour bar) | keypoints (only when some shown sample stores them). Invalid pixels grey.
"""
from __future__ import annotations

import functools
import io
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from ..errors import InputError
from ..fields import FIELDS, map_fields
from .colours import (
    CLASS_COLOURS,
    CLASS_LABELS,
    INVALID_GREY,
    KEYPOINT_MAP,
    KEYPOINT_SCALE,
    KEYPOINT_TICKS,
    keypoint_positions,
    normal_key,
    normal_rgb,
    semantic_rgb,
)

if TYPE_CHECKING:  # matplotlib is imported by the functions that draw (report.html does not use them)
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

MAX_SIDE = 320          # samples are downsampled to this longest side before drawing
COLUMN_INCHES = 3.0
ROW_INCHES = 2.4
LEGEND_INCHES = 0.5     # strip above the rows for the class legend
DPI = 100
MAX_KEYPOINTS = 2048    # highest-scoring keypoints drawn per sample
_GREY = tuple(c / 255.0 for c in INVALID_GREY)


def _nearest(array: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resample of (H, W, ...) to hw, any dtype (bool masks included)."""
    H, W = array.shape[:2]
    rows = np.minimum(((np.arange(hw[0]) + 0.5) * H / hw[0]).astype(np.int64), H - 1)
    cols = np.minimum(((np.arange(hw[1]) + 0.5) * W / hw[1]).astype(np.int64), W - 1)
    return array[rows][:, cols]


def downsample(sample: dict, max_side: int = MAX_SIDE) -> dict:
    """Every map of the sample (labelgen.fields) with the longest side at most max_side (image: area; other
    maps: nearest); keypoints scaled to the new grid. Adds "sn_norm" = |V*| (H, W)."""
    H, W = sample["image"].shape[:2]
    scale = min(1.0, max_side / max(H, W))
    hw = (max(1, round(H * scale)), max(1, round(W * scale)))
    small = {"name": sample["name"]}
    small["image"] = sample["image"] if hw == (H, W) else cv2.resize(sample["image"], hw[::-1],
                                                                       interpolation=cv2.INTER_AREA)
    for field in map_fields():
        if field.name != "image" and field.name in sample:
            small[field.name] = _nearest(sample[field.name], hw)
    small["sn_norm"] = vector_norm(small["sn_vector"])
    if sample.get("keypoints") is not None:
        order = np.argsort(-np.asarray(sample["keypoint_scores"]), kind="stable")[:MAX_KEYPOINTS]
        small["keypoints"] = np.asarray(sample["keypoints"], np.float32)[order] * np.float32(
            [hw[1] / W, hw[0] / H])
        small["keypoint_scores"] = np.asarray(sample["keypoint_scores"], np.float32)[order]
    return small


def _cmap(name: str):
    import matplotlib

    return matplotlib.colormaps[name].with_extremes(bad=_GREY)


def _heatmap(fig, ax, values, valid, cmap):
    image = ax.imshow(np.ma.masked_array(values, mask=~valid), cmap=_cmap(cmap), vmin=0.0, vmax=1.0,
                      interpolation="nearest")
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.02)


def vector_norm(vectors: np.ndarray) -> np.ndarray:
    return np.sqrt((vectors ** 2).sum(-1))


def valid_mask(s, field) -> np.ndarray:
    return s[field.valid] if field.valid else np.ones(s[field.name].shape[:2], bool)


# how a field's preview style draws it: (fig, ax, downsampled sample, field)
STYLES: dict[str, Callable] = {
    "image": lambda fig, ax, s, f: ax.imshow(s[f.name]),
    "classes": lambda fig, ax, s, f: ax.imshow(semantic_rgb(s[f.name]), interpolation="nearest"),
    "normals": lambda fig, ax, s, f: ax.imshow(normal_rgb(s[f.name], valid_mask(s, f)), interpolation="nearest"),
    "unit": lambda fig, ax, s, f: _heatmap(fig, ax, s[f.name], valid_mask(s, f), "viridis"),
    "norm": lambda fig, ax, s, f: _heatmap(fig, ax, vector_norm(s[f.name]), valid_mask(s, f), "magma"),
}


def _draw_keypoints(fig, ax, s):
    ax.imshow(s["image"])
    if s.get("keypoints") is None:
        ax.text(0.5, 0.5, "none stored", transform=ax.transAxes, ha="center", va="center", color="white",
                fontsize=11, bbox={"facecolor": "black", "alpha": 0.6})
        return
    xy = s["keypoints"]
    H, W = s["image"].shape[:2]
    points = ax.scatter(xy[:, 0], xy[:, 1], s=12, c=keypoint_positions(s["keypoint_scores"]), cmap=KEYPOINT_MAP,
                        vmin=0.0, vmax=1.0, edgecolors="black", linewidths=0.4)
    bar = fig.colorbar(points, ax=ax, fraction=0.046, pad=0.02)
    bar.set_ticks([position for position, _ in KEYPOINT_TICKS], labels=[label for _, label in KEYPOINT_TICKS])
    bar.set_label(KEYPOINT_SCALE, fontsize=8)
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    top = float(np.max(s["keypoint_scores"])) if len(xy) else 0.0
    ax.text(0.02, 0.98, f"{len(xy)}, highest score {top:.3g}", transform=ax.transAxes, ha="left", va="top",
            color="white", fontsize=9, bbox={"facecolor": "black", "alpha": 0.6, "pad": 1})


@dataclass(frozen=True)
class Column:
    title: str
    draw: Callable


KEYPOINT_COLUMN = Column("keypoints", _draw_keypoints)


def base_columns() -> tuple[Column, ...]:
    """One column per field that declares a preview (labelgen.fields), in table order."""
    return tuple(Column(f.preview[0], functools.partial(_draw_field, field=f))
                 for f in FIELDS.values() if f.preview is not None)


def _draw_field(fig, ax, s, *, field):
    STYLES[field.preview[1]](fig, ax, s, field)


def columns_for(samples: list[dict]) -> tuple[Column, ...]:
    """The fields' columns, plus keypoints when any of the samples stores them."""
    has_keypoints = any(s.get("keypoints") is not None for s in samples)
    return base_columns() + ((KEYPOINT_COLUMN,) if has_keypoints else ())


def _patches(named_colours) -> list[Patch]:
    from matplotlib.patches import Patch

    return [Patch(facecolor=np.array(rgb) / 255.0, edgecolor="0.3", label=name) for name, rgb in named_colours]


def class_legend_handles() -> list[Patch]:
    return _patches((CLASS_LABELS[c], rgb) for c, rgb in CLASS_COLOURS.items())


def normal_key_handles() -> list[Patch]:
    """The normals column's key: the colour of a normal facing each NORMAL_KEY direction."""
    return _patches(normal_key())


def render_preview(samples: list[dict], *, max_side: int = MAX_SIDE) -> Figure:
    """Contact sheet of read-contract samples: figure of len(samples) x len(columns) image axes (plus colour
    bars, keypoints' too), column titles on the first row, sample names on the left, the class legend and the
    normals' key on top.
    Size: (columns * COLUMN_INCHES, rows * ROW_INCHES + LEGEND_INCHES) inches at DPI."""
    if not samples:
        raise InputError("nothing to preview: no samples given", kind="empty_preview",
                         hint="the dataset has no samples written; check OUT/report.json for failures")
    from matplotlib.figure import Figure

    small = [downsample(s, max_side) for s in samples]
    columns = columns_for(small)
    fig = Figure(figsize=(len(columns) * COLUMN_INCHES, len(small) * ROW_INCHES + LEGEND_INCHES), dpi=DPI,
                 layout="constrained")
    grid = fig.subplots(len(small), len(columns), squeeze=False)
    for row, sample in enumerate(small):
        for col, column in enumerate(columns):
            ax = grid[row, col]
            column.draw(fig, ax, sample)
            ax.set_xticks([])
            ax.set_yticks([])
            if row == 0:
                ax.set_title(column.title, fontsize=12)
        grid[row, 0].set_ylabel(sample["name"], fontsize=9)
    fig.legend(handles=class_legend_handles(), loc="outside upper left", ncol=len(CLASS_COLOURS),
               fontsize=10, frameon=False, title="reliability classes", title_fontsize=10)
    fig.legend(handles=normal_key_handles(), loc="outside upper right", ncol=len(normal_key()), fontsize=10,
               frameon=False, title="normals: the way a surface faces", title_fontsize=10)
    fig.preview_layout = {"rows": [s["name"] for s in small], "columns": [c.title for c in columns],
                          "normals_key": [name for name, _ in normal_key()],
                          "keypoint_scale": KEYPOINT_SCALE if KEYPOINT_COLUMN in columns else None}
    return fig


def figure_png(fig: Figure, metadata: dict | None = None) -> bytes:
    """PNG bytes of a figure at its own size and dpi."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", metadata=metadata)
    return buffer.getvalue()


def choose_indices(dataset, n: int = 8, names: list[str] | None = None, seed: int = 0) -> list[int]:
    """Which samples to show: the named ones (in the given order), else n drawn without replacement with
    `seed`, in dataset order."""
    if names:
        missing = [name for name in names if name not in set(dataset.names)]
        if missing:
            raise InputError(f"no samples named {missing} in the dataset", path=getattr(dataset, "root", None),
                             kind="unknown_sample", hint=f"names look like {dataset.names[:3]}")
        return [dataset.index_of(name) for name in names]
    if n < 1:
        raise InputError(f"-n must be at least 1, got {n}", kind="bad_argument")
    count = min(n, len(dataset))
    return sorted(np.random.default_rng(seed).choice(len(dataset), size=count, replace=False).tolist())


def preview_png(dataset, indices: list[int], *, max_side: int = MAX_SIDE) -> bytes:
    """PNG bytes of the contact sheet of dataset[indices]; the layout is in the PNG's Description text."""
    fig = render_preview([dataset[i] for i in indices], max_side=max_side)
    return figure_png(fig, {"Title": "labelgen preview", "Description": json.dumps(fig.preview_layout)})


def write_preview(out_dir, path, *, n: int = 8, names: list[str] | None = None, seed: int = 0,
                  max_side: int = MAX_SIDE) -> Path:
    """Write the contact sheet of the dataset at out_dir to `path` (PNG); returns the path."""
    from ..shards.reader import open_dataset

    dataset = open_dataset(out_dir)
    try:
        if len(dataset) == 0:
            raise InputError("the dataset has no samples to preview", path=out_dir, kind="empty_dataset",
                             hint="see OUT/report.json or OUT/report.html for why samples failed")
        png = preview_png(dataset, choose_indices(dataset, n, names, seed), max_side=max_side)
    finally:
        dataset.close()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(png)
    return path
