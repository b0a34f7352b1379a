"""`labelgen inspect`: a plain-text summary of a finished dataset."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..report.run_report import read_run_report
from ..shards.reader import read_index
from .problems import failures_words, hint_lines, problem_line, split_index_problems


def _quantiles(histogram: dict, qs=(0.05, 0.25, 0.5, 0.75, 0.95)) -> list[float]:
    counts = np.asarray(histogram["counts"], np.float64)
    edges = np.asarray(histogram["edges"])
    if counts.sum() == 0:
        return [float("nan")] * len(qs)
    cdf = np.concatenate([[0.0], np.cumsum(counts) / counts.sum()])
    return [float(np.interp(q, cdf, edges)) for q in qs]


def inspect_dataset(out_dir) -> str:
    """Samples, shards, bytes/sample, class fractions, stability quantiles, failures."""
    out_dir = Path(out_dir)
    index = read_index(out_dir)
    report = read_run_report(out_dir)
    total_bytes = sum(s["bytes"] for s in index["shards"])
    n = index["num_samples"]
    rows = [("dataset", str(out_dir)), ("samples", str(n)), ("shards", str(index["num_shards"])),
            ("pairs", str(index.get("num_pairs", 0))), ("bytes/sample", f"{total_bytes / max(n, 1) / 1e6:.2f} MB"),
            ("labelgen / spec", f"{index['labelgen_version']} / v{index['spec_version']}")]
    pixels = report.get("class_pixels", {})
    total = sum(pixels.values())
    for name, count in pixels.items():
        rows.append((f"class {name}", f"{100 * count / total:.1f} %" if total else "-"))
    if "stability_histogram" in report:
        q = _quantiles(report["stability_histogram"])
        rows.append(("stability p5/25/50/75/95", " / ".join(f"{v:.2f}" for v in q)))
    left_out, other = split_index_problems(report)
    rows.append(("failures", failures_words(report)))
    width = max(len(k) for k, _ in rows)
    lines = [f"{k:<{width}}  {v}" for k, v in rows]
    shown = [*other, *left_out, *report.get("failures", [])][:20]
    lines += [f"  - {line}" for line in [*map(problem_line, shown), *hint_lines(shown)]]
    return "\n".join(lines)
