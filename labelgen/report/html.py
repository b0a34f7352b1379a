"""OUT/report.html: one static, self-contained page (inline CSS, PNGs as data URIs, no scripts, no links out).

Built from OUT/report.json (what `labelgen run` measured) and OUT/index.json (what it wrote); every field may be
missing (older runs, zero samples written), and each section then says what was not recorded.
"""
from __future__ import annotations

import datetime
import html
import json
from collections.abc import Callable
from pathlib import Path

from ..errors import InputError, LabelgenError
from ..files.atomic import atomic_write
from ..io.sfm_scale import scale_line
from ..output_layout import INDEX_FILE, REPORT_FILE, REPORT_HTML_FILE
from ..shards.reader import open_dataset
from .plots import CLASS_ORDER, class_fraction_svg, stability_histogram_svg
from .preview import choose_indices
from .run_report import read_run_report
from .sheet import SheetRow, contact_sheet, sheet_row
from .timings import phases, worker_stages

PREVIEW_ROWS = 4
RowReader = Callable[[list[int]], list[SheetRow]]
FAILURE_COLUMNS = ("name", "path", "kind", "error", "message", "hint", "shard")
NOT_RECORDED = "not recorded"

# the page may load nothing and run nothing: a stray external asset or script shows up as a console error
_CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"
_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1400px; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #f0f0f0; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
td.path, td.message { font-family: monospace; word-break: break-all; }
pre { background: #f6f6f6; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
img { max-width: 100%; height: auto; } .note { color: #666; font-style: italic; }
.bad { color: #b00020; font-weight: bold; }
table.sheet td, table.sheet th { border: none; padding: 2px; } table.sheet th.name { font-size: 0.8em; }
.swatch { display: inline-block; width: 0.9em; height: 0.9em; border: 1px solid #555; margin: 0 0.2em; }
.bar { display: inline-block; width: 8em; height: 0.8em; border: 1px solid #555; vertical-align: middle; }
"""


def esc(value) -> str:
    return html.escape(str(value), quote=True)


def _number(value, unit: str = "", digits: int = 2) -> str:
    if value is None:
        return NOT_RECORDED
    if isinstance(value, float):
        return f"{value:.{digits}f}{unit}"
    return f"{value}{unit}"


def _bytes(value) -> str:
    if value is None:
        return NOT_RECORDED
    size = float(value)
    for unit in ("B", "kB", "MB", "GB"):
        if size < 1000 or unit == "GB":
            return f"{size:.1f} {unit}"
        size /= 1000


def _note(text: str) -> str:
    return f'<p class="note">{esc(text)}</p>'


def _key_value_table(rows) -> str:
    body = "".join(f'<tr><th>{esc(k)}</th><td class="num">{esc(v)}</td></tr>' for k, v in rows)
    return f"<table>{body}</table>"


def summary_section(report: dict, index: dict) -> str:
    failures = report.get("failures")
    problems = report.get("index_problems")
    rows = [
        ("samples total", _number(report.get("samples_total"))),
        ("samples written", _number(report.get("samples_written", index.get("num_samples")))),
        ("samples failed", _number(report.get("samples_failed", None if failures is None else len(failures)))),
        ("index problems", _number(None if problems is None else len(problems))),
        ("shards", _number(report.get("num_shards", index.get("num_shards")))),
        ("throughput", _number(report.get("samples_per_s"), " samples/s")),
        ("labelling time", _number((report.get("timings") or {}).get("labelling_s"), " s")),
        ("bytes per sample", _bytes(report.get("bytes_per_sample"))),
        ("device", report.get("device", NOT_RECORDED)),
        ("scheduler", report.get("scheduler", NOT_RECORDED)),
        ("data root", report.get("data_root") or NOT_RECORDED),
        ("labelgen version", index.get("labelgen_version", NOT_RECORDED)),
        ("spec version", index.get("spec_version", NOT_RECORDED)),
        ("taxonomy hash", index.get("taxonomy_hash") or NOT_RECORDED),
    ]
    if report.get("depth_scale"):
        rows.append(("depth scale", scale_line(report["depth_scale"])))
    return "".join(["<h2>Run summary</h2>", _key_value_table(rows), depth_scale_section(report.get("depth_scale")),
                    timings_section(report.get("timings"))])


def depth_scale_section(summary: dict | None) -> str:
    """Per image, MoGe-2's depth against the COLMAP points' depth (labelgen.io.sfm_scale)."""
    if not summary:
        return ""
    rows = [{"image": name, **{key: f"{value:.4g}" if isinstance(value, float) else value
                               for key, value in entry.items()}} for name, entry in summary["per_image"].items()]
    return "".join(["<h3>Depth scale</h3>",
                    _note("For each image given MoGe-2's depth whose COLMAP model holds points it sees: the median "
                          "(and quartiles) over those points of MoGe's depth at the pixel the point was observed in "
                          "over the point's depth in that camera. 1 for a metric model; for a model of arbitrary "
                          "scale, the same for all images when MoGe's depth is consistent."),
                    problems_table(rows, ("image", "ratio", "q25", "q75", "points"))])


def timings_section(timings: dict | None) -> str:
    """The wall-clock phases (adding up to the wall time) and, apart, the shard stages' summed worker time."""
    if not timings:
        return ""
    parts = ["<h3>Timings</h3>"]
    wall = phases(timings)
    if wall is None:
        parts.append(_key_value_table((k, _number(v, " s")) for k, v in timings.items()))
    else:
        parts += [_note("Wall clock from the run's start; the phases follow each other and add up to the wall "
                        f"time. The workers were ready {timings['start_up_s']:.2f} s after the start, "
                        f"{min(timings['start_up_s'], timings['index_s']):.2f} s of it during indexing."),
                  _key_value_table((label, _number(seconds, " s")) for label, seconds in wall)]
    stages = worker_stages(timings)
    if stages:
        parts += [_note("Worker time of the shards this run built, summed over shards: several workers run at "
                        "once and each reads its next batch while it labels one, so these overlap the labelling "
                        "above and each other."),
                  _key_value_table((label, _number(seconds, " s")) for label, seconds in stages)]
    return "".join(parts)


def problems_table(entries, columns) -> str:
    head = "".join(f"<th>{esc(c)}</th>" for c in columns)
    rows = []
    for entry in entries:
        entry = entry if isinstance(entry, dict) else {"message": entry}
        cells = "".join(f'<td class="{c}">{esc("" if entry.get(c) is None else entry.get(c))}</td>'
                        for c in columns)
        rows.append(f"<tr>{cells}</tr>")
    return f"<table><tr>{head}</tr>{''.join(rows)}</table>"


def failures_section(report: dict) -> str:
    parts = ["<h2>Failures</h2>"]
    failures = report.get("failures")
    if failures is None:
        parts.append(_note("Failures were not recorded by this run."))
    elif not failures:
        parts.append(_note("No sample failed."))
    else:
        parts += [f'<p class="bad">{len(failures)} sample(s) failed and were skipped.</p>',
                  problems_table(failures, FAILURE_COLUMNS)]
    problems = report.get("index_problems")
    if problems:
        parts += ["<h3>Index problems</h3>", f'<p class="bad">{len(problems)} input(s) rejected while indexing.</p>',
                  problems_table(problems, FAILURE_COLUMNS[:-1])]
    return "".join(parts)


def classes_section(report: dict) -> str:
    parts = ["<h2>Semantic reliability classes</h2>"]
    class_pixels = report.get("class_pixels")
    if not class_pixels or not sum(class_pixels.values()):
        return "".join(parts + [_note("Class pixel counts were not recorded (or no pixels were labelled).")])
    total = sum(class_pixels.values())
    rows = [(name, f"{class_pixels.get(name, 0)} px ({100 * class_pixels.get(name, 0) / total:.1f} %)")
            for name in CLASS_ORDER]
    return "".join(parts + [class_fraction_svg(class_pixels), _key_value_table(rows)])


def stability_section(report: dict) -> str:
    parts = ["<h2>Depth stability</h2>"]
    histogram = report.get("stability_histogram") or {}
    edges, counts = histogram.get("edges"), histogram.get("counts")
    if not edges or not counts or len(edges) != len(counts) + 1:
        return "".join(parts + [_note("The stability histogram was not recorded.")])
    return "".join(parts + [stability_histogram_svg(edges, counts)])


def unmapped_section(report: dict) -> str:
    parts = ["<h2>Unmapped category names</h2>"]
    unmapped = report.get("unmapped")
    if unmapped is None:
        return "".join(parts + [_note("Unmapped names were not recorded by this run.")])
    if not unmapped:
        return "".join(parts + [_note("Every category name was found in the taxonomy.")])
    ordered = sorted(unmapped.items(), key=lambda item: (-item[1], item[0]))
    parts.append(_note("Names found in no taxonomy table; their pixels got the spec's 'unknown' class. "
                       "Add them to a user taxonomy table to map them."))
    body = "".join(f'<tr><td>{esc(name)}</td><td class="num">{esc(count)}</td></tr>' for name, count in ordered)
    return "".join(parts + [f"<table><tr><th>category name</th><th>pixels</th></tr>{body}</table>"])


def preview_section(dataset, dataset_problem: str | None, rows: int, row_reader: RowReader | None = None) -> str:
    """row_reader(indices) -> SheetRows draws the chosen samples' rows elsewhere (default: here, from dataset)."""
    parts = ["<h2>Preview</h2>"]
    if dataset is None:
        return "".join(parts + [_note(f"The dataset could not be opened: {dataset_problem}")])
    if len(dataset) == 0:
        return "".join(parts + [_note("No samples were written, so there is nothing to preview.")])
    try:
        indices = choose_indices(dataset, rows, seed=0)
        sheet = contact_sheet(row_reader(indices) if row_reader else [sheet_row(dataset[i]) for i in indices])
    except LabelgenError as err:
        return "".join(parts + [_note(f"The preview could not be drawn: {err}")])
    parts.append(_note(f"{min(rows, len(dataset))} of {len(dataset)} samples; "
                       "labelgen preview OUT -n N -o preview.png draws more."))
    return "".join(parts + [sheet])


def settings_section(report: dict, index: dict) -> str:
    spec = report.get("spec", index.get("spec"))
    config = report.get("config", index.get("config"))
    parts = ["<h2>Spec constants</h2>"]
    if spec:
        parts.append(_key_value_table((k, json.dumps(v)) for k, v in spec.items()))
    else:
        parts.append(_note("Spec constants were not recorded."))
    parts.append("<h2>Run configuration</h2>")
    if config:
        parts.append(f"<pre>{esc(json.dumps(config, indent=2, sort_keys=True, default=str))}</pre>")
    else:
        parts.append(_note("The run configuration was not recorded."))
    return "".join(parts)


def render_report(report: dict, dataset, *, title: str, dataset_problem: str | None = None,
                  preview_rows: int = PREVIEW_ROWS, row_reader: RowReader | None = None) -> str:
    """The whole page as a string. dataset: an open Dataset or None (then dataset_problem says why);
    row_reader: see preview_section."""
    index = dataset.index if dataset is not None else {}
    stamp = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M:%S %Z")
    sections = [summary_section(report, index), failures_section(report), classes_section(report),
                stability_section(report), unmapped_section(report),
                preview_section(dataset, dataset_problem, preview_rows, row_reader), settings_section(report, index)]
    missing = "" if report else _note(f"This run wrote no {REPORT_FILE}; only what {INDEX_FILE} holds is shown.")
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<meta http-equiv="Content-Security-Policy" content="{_CSP}">'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>labelgen report: {esc(title)}</title><style>{_CSS}</style></head>\n<body>"
            f"<h1>labelgen run report</h1><p><code>{esc(title)}</code> &middot; written {esc(stamp)}</p>"
            f"{missing}{''.join(sections)}</body></html>\n")


def write_report(out_dir, *, preview_rows: int = PREVIEW_ROWS, row_reader: RowReader | None = None) -> Path:
    """(Re)write OUT/report.html from OUT/report.json and the dataset; returns its path. row_reader: see
    preview_section (`labelgen run` draws the preview rows on its workers)."""
    out_dir = Path(out_dir)
    report = read_run_report(out_dir)
    dataset, dataset_problem = None, None
    try:
        dataset = open_dataset(out_dir)
    except LabelgenError as err:
        dataset_problem = str(err)
    if not report and dataset is None:
        raise InputError(f"neither {REPORT_FILE} nor a readable {INDEX_FILE}: not a labelgen output folder",
                         path=out_dir, kind="not_a_run", hint=f"{dataset_problem}; run `labelgen run` first")
    try:
        page = render_report(report, dataset, title=str(out_dir.resolve()), dataset_problem=dataset_problem,
                             preview_rows=preview_rows, row_reader=row_reader)
    finally:
        if dataset is not None:
            dataset.close()
    path = out_dir / REPORT_HTML_FILE
    atomic_write(path, page)
    return path
