"""The report's preview: an HTML table of small PNGs, one row per sample, one column per field that declares a
preview (labelgen.fields) plus keypoints, drawn with numpy and OpenCV (the matplotlib contact sheet of
`labelgen preview` costs seconds to import and render, too much for a page written at the end of every run).
Same columns and colourings as the preview: each preview style has a cell renderer here."""
from __future__ import annotations

import html
from dataclasses import dataclass

import cv2
import numpy as np

from ..fields import FIELDS
from .colours import (
    CLASS_COLOURS,
    CLASS_LABELS,
    KEYPOINT_MAP,
    KEYPOINT_SCALE,
    KEYPOINT_TICKS,
    heat_lut,
    heat_rgb,
    keypoint_positions,
    normal_key,
    normal_rgb,
    semantic_rgb,
)
from .plots import png_data_uri
from .preview import MAX_KEYPOINTS, MAX_SIDE, downsample, valid_mask, vector_norm

HEAT_STYLES = {"unit": "viridis", "norm": "magma"}  # preview styles drawn through a colour map (0..1)

# how a preview style (Field.preview, see preview.STYLES) colours a downsampled field: (sample, field) -> RGB
CELL_STYLES = {
    "image": lambda s, f: s[f.name],
    "classes": lambda s, f: semantic_rgb(s[f.name]),
    "normals": lambda s, f: normal_rgb(s[f.name], valid_mask(s, f)),
    "unit": lambda s, f: heat_rgb(s[f.name], valid_mask(s, f), HEAT_STYLES["unit"]),
    "norm": lambda s, f: heat_rgb(vector_norm(s[f.name]), valid_mask(s, f), HEAT_STYLES["norm"]),
}


def _preview_fields():
    return [f for f in FIELDS.values() if f.preview is not None]


def _keypoints(s: dict) -> np.ndarray:
    image = np.array(s["image"])  # a copy: the image column shows it without markers
    if s.get("keypoints") is None:
        return image
    colours = heat_lut(KEYPOINT_MAP)[np.rint(keypoint_positions(s["keypoint_scores"]) * 255).astype(np.uint8)]
    for (x, y), colour in zip(s["keypoints"][:MAX_KEYPOINTS], colours):
        cv2.circle(image, (round(float(x)), round(float(y))), 2, tuple(int(c) for c in colour), -1, cv2.LINE_AA)
    return image


@dataclass(frozen=True)
class SheetRow:
    """One sample's row: its name and column title -> PNG bytes; the keypoints cell is the image with the
    sample's keypoints drawn (plain image when it stores none)."""

    name: str
    cells: dict[str, bytes]
    has_keypoints: bool


def sheet_row(sample: dict, max_side: int = MAX_SIDE) -> SheetRow:
    """The row of one read-contract sample (downsampled, see preview.downsample)."""
    s = downsample(sample, max_side)
    cells = {f.preview[0]: CELL_STYLES[f.preview[1]](s, f) for f in _preview_fields()}
    cells["keypoints"] = _keypoints(s)
    return SheetRow(s["name"], {title: _png(cell) for title, cell in cells.items()}, s.get("keypoints") is not None)


def read_sheet_row(out_dir, index: int) -> SheetRow:
    """sheet_row of sample `index` of the dataset at out_dir (`labelgen run` calls it on its workers, where
    the reader's numba kernels are loaded already: a fresh process would load them first)."""
    from ..shards.reader import open_dataset

    dataset = open_dataset(out_dir)
    try:
        return sheet_row(dataset[index])
    finally:
        dataset.close()


def _png(rgb: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise RuntimeError("OpenCV failed to encode a PNG")
    return data.tobytes()


def _scale(cmap: str, low: str = "0", high: str = "1") -> str:
    lut = heat_lut(cmap)
    stops = ", ".join("#{:02x}{:02x}{:02x}".format(*rgb) for rgb in [*lut[::32].tolist(), lut[-1].tolist()])
    return f'{low} <span class="bar" style="background: linear-gradient(to right, {stops})"></span> {high}'


def _swatches(named_colours) -> str:
    return "".join(f'<span class="swatch" style="background: rgb{tuple(rgb)}"></span>{html.escape(name)} '
                   for name, rgb in named_colours)


def legend(keypoints: bool) -> str:
    """Class swatches, the normals' key, and the colour scales of the heat-map columns and of keypoints."""
    classes = _swatches((CLASS_LABELS[c], rgb) for c, rgb in CLASS_COLOURS.items())
    scales = [f"{html.escape(f.preview[0])}: {_scale(HEAT_STYLES[f.preview[1]])}" for f in _preview_fields()
              if f.preview[1] in HEAT_STYLES]
    if keypoints:
        scales.append(f"keypoints, {html.escape(KEYPOINT_SCALE)}: "
                      f"{_scale(KEYPOINT_MAP, KEYPOINT_TICKS[0][1], KEYPOINT_TICKS[-1][1])}")
    return (f'<p class="legend">reliability: {classes}<br>normals, the way each faces: {_swatches(normal_key())}'
            f'<br>{"; ".join(scales)}; invalid pixels grey.</p>')


def contact_sheet(rows: list[SheetRow]) -> str:
    """The table of the rows (a keypoints column when any of them stores keypoints)."""
    titles = [title for title in rows[0].cells if title != "keypoints" or any(r.has_keypoints for r in rows)]
    head = "".join(f"<th>{html.escape(title)}</th>" for title in titles)
    body = "".join(f'<tr><th class="name">{html.escape(row.name)}</th>'
                   + "".join(f'<td><img src="{png_data_uri(row.cells[title])}" alt="{html.escape(title)} of '
                             f'{html.escape(row.name)}"></td>' for title in titles) + "</tr>"
                   for row in rows)
    return f'<table class="sheet"><tr><th></th>{head}</tr>{body}</table>{legend("keypoints" in titles)}'
