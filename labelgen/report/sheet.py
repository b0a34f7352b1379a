"""The report's preview: an HTML table of small PNGs, one row per sample, one column per label, drawn with
numpy and OpenCV (the matplotlib contact sheet of `labelgen preview` costs seconds to import and render,
too much for a page written at the end of every run). Same columns and colourings as the preview."""
from __future__ import annotations

import html

import cv2
import numpy as np

from .colours import CLASS_COLOURS, CLASS_LABELS, heat_lut, heat_rgb, normal_rgb, semantic_rgb
from .plots import png_data_uri
from .preview import MAX_KEYPOINTS, MAX_SIDE, downsample

_HEATS = {"stability s*": ("stability", "stability_valid", "viridis"), "|V*|": ("sn_norm", "sn_valid", "magma")}


def _keypoints(s: dict) -> np.ndarray:
    image = np.array(s["image"])  # a copy: the image column shows it without markers
    if s.get("keypoints") is None:
        return image
    colours = heat_lut("cool")[np.rint(np.clip(s["keypoint_scores"], 0, 1) * 255).astype(np.uint8)]
    for (x, y), colour in zip(s["keypoints"][:MAX_KEYPOINTS], colours):
        cv2.circle(image, (round(float(x)), round(float(y))), 2, tuple(int(c) for c in colour), -1, cv2.LINE_AA)
    return image


def cells(s: dict, keypoints: bool) -> dict[str, np.ndarray]:
    """Column title -> RGB uint8 cell of one downsampled sample (see preview.downsample)."""
    out = {"image": s["image"], "reliability": semantic_rgb(s["semantic"]),
           "normals": normal_rgb(s["normal"], s["normal_valid"])}
    for title, (key, valid, cmap) in _HEATS.items():
        out[title] = heat_rgb(s[key], s[valid], cmap)
    if keypoints:
        out["keypoints"] = _keypoints(s)
    return out


def _png(rgb: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise RuntimeError("OpenCV failed to encode a PNG")
    return data.tobytes()


def _scale(cmap: str) -> str:
    lut = heat_lut(cmap)
    stops = ", ".join("#{:02x}{:02x}{:02x}".format(*rgb) for rgb in [*lut[::32].tolist(), lut[-1].tolist()])
    return f'0 <span class="bar" style="background: linear-gradient(to right, {stops})"></span> 1'


def legend() -> str:
    """Class swatches and the colour scales of the heat-map columns."""
    swatches = "".join(f'<span class="swatch" style="background: rgb{tuple(rgb)}"></span>'
                       f"{html.escape(CLASS_LABELS[c])} " for c, rgb in CLASS_COLOURS.items())
    scales = " ".join(f"{html.escape(title)}: {_scale(cmap)}" for title, (_, _, cmap) in _HEATS.items())
    return f'<p class="legend">reliability: {swatches}&nbsp; {scales}; invalid pixels grey.</p>'


def contact_sheet(samples: list[dict], max_side: int = MAX_SIDE) -> str:
    """The table for read-contract samples (a keypoints column when any of them stores keypoints)."""
    small = [downsample(s, max_side) for s in samples]
    keypoints = any(s.get("keypoints") is not None for s in small)
    rows = [(s["name"], cells(s, keypoints)) for s in small]
    head = "".join(f"<th>{html.escape(title)}</th>" for title in rows[0][1])
    body = "".join(f'<tr><th class="name">{html.escape(name)}</th>'
                   + "".join(f'<td><img src="{png_data_uri(_png(cell))}" alt="{html.escape(title)} of '
                             f'{html.escape(name)}"></td>' for title, cell in row.items()) + "</tr>"
                   for name, row in rows)
    return f'<table class="sheet"><tr><th></th>{head}</tr>{body}</table>{legend()}'
