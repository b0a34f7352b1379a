"""Run-report charts as inline SVG (no plotting library: the report is written at the end of every run)."""
from __future__ import annotations

import base64
import html

import numpy as np

from .colours import CLASS_COLOURS, CLASS_LABELS

CLASS_ORDER = tuple(CLASS_LABELS[c] for c in CLASS_COLOURS)  # volatile, stable, dynamic, short_term, ignore
_COLOUR_OF = {CLASS_LABELS[c]: rgb for c, rgb in CLASS_COLOURS.items()}
_COLOUR_OF["ignore"] = (90, 90, 90)  # black bars would hide their labels
_FONT = 'font-family="system-ui, sans-serif" font-size="12"'


def _hex(rgb) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(c) for c in rgb))


def _svg(width: int, height: int, title: str, body: list[str]) -> str:
    return (f'<svg width="{width}" height="{height}" '
            f'viewBox="0 0 {width} {height}" role="img" aria-label="{html.escape(title)}" {_FONT}>'
            f'<text x="{width / 2}" y="16" text-anchor="middle" font-size="14">{html.escape(title)}</text>'
            f'{"".join(body)}</svg>')


def class_fraction_svg(class_pixels: dict) -> str:
    """Horizontal bars: fraction of all labelled-grid pixels per class (volatile..short_term, ignore)."""
    counts = np.array([float(class_pixels.get(name, 0)) for name in CLASS_ORDER])
    fractions = counts / max(counts.sum(), 1.0)
    left, bar_width, row = 90, 400, 26
    body = []
    for k, (name, fraction) in enumerate(zip(CLASS_ORDER, fractions)):
        y = 28 + k * row
        body += [f'<text x="{left - 8}" y="{y + 15}" text-anchor="end">{name}</text>',
                 (f'<rect x="{left}" y="{y}" width="{fraction * bar_width:.1f}" height="20" '
                  f'fill="{_hex(_COLOUR_OF[name])}" stroke="#555"/>'),
                 f'<text x="{left + fraction * bar_width + 6:.1f}" y="{y + 15}">{100 * fraction:.1f} %</text>']
    return _svg(left + bar_width + 70, 36 + len(CLASS_ORDER) * row, "semantic reliability classes", body)


def stability_histogram_svg(edges, counts) -> str:
    """Bars of the s* histogram over valid pixels; edges (B+1,), counts (B,)."""
    edges, counts = np.asarray(edges, np.float64), np.asarray(counts, np.float64)
    left, top, width, height = 50, 28, 480, 150
    span = max(edges[-1] - edges[0], 1e-12)
    peak = max(counts.max(), 1.0)
    body = [f'<line x1="{left}" y1="{top + height}" x2="{left + width}" y2="{top + height}" stroke="#333"/>']
    for lo, hi, count in zip(edges[:-1], edges[1:], counts):
        x, w = left + (lo - edges[0]) / span * width, (hi - lo) / span * width
        h = count / peak * height
        body.append(f'<rect x="{x:.1f}" y="{top + height - h:.1f}" width="{max(w - 1, 0.5):.1f}" height="{h:.1f}" '
                    f'fill="#3b7dd8"><title>{lo:.2f}-{hi:.2f}: {int(count)} px</title></rect>')
    for value in np.linspace(edges[0], edges[-1], 6):
        x = left + (value - edges[0]) / span * width
        body.append(f'<text x="{x:.1f}" y="{top + height + 16}" text-anchor="middle">{value:.1f}</text>')
    body += [f'<text x="{left + width / 2}" y="{top + height + 34}" text-anchor="middle">stability s*</text>',
             f'<text x="{left - 6}" y="{top + 10}" text-anchor="end">{int(peak)}</text>',
             f'<text x="{left - 6}" y="{top + height}" text-anchor="end">0</text>']
    return _svg(left + width + 20, top + height + 44, "depth-stability histogram (valid pixels)", body)


def png_data_uri(png: bytes) -> str:
    """data: URI of PNG bytes, for self-contained HTML."""
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")
