"""What an evaluation writes and prints: results.json (strict JSON: infinite errors become null), the pose
pairs CSV, and the comparison table across extractors."""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from ..files.atomic import atomic_write

PAIR_CSV_COLUMNS = ("extractor", "name0", "name1", "error_deg", "error_R_deg", "error_t_deg", "matches",
                    "inliers", "failure")


def strict(value):
    """A JSON-ready copy: numpy scalars and arrays to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(key): strict(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict(item) for item in value]
    if isinstance(value, np.ndarray):
        return strict(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: Path, data) -> None:
    """Write strict JSON atomically."""
    text = json.dumps(strict(data), indent=1, allow_nan=False) + "\n"
    atomic_write(path, text)


def combined(results: dict[str, dict], table: list[dict]) -> dict:
    """results.json's content: the one extractor's results as they are, or for several
    {"table": rows, "extractors": {name: results}}."""
    if len(results) == 1:
        return next(iter(results.values()))
    return {"table": table, "extractors": results}


def pose_table(results: dict[str, dict]) -> list[dict]:
    rows = []
    for name, result in results.items():
        per_pair = result["per_pair"]
        summary = {key: result[key] for key in ("auc@5", "auc@10", "auc@20", "pairs")}
        rows.append({"extractor": name, **summary,
                     "failed": sum(row["failure"] is not None for row in per_pair),
                     "mean_matches": float(np.mean([row["matches"] for row in per_pair])),
                     "mean_inliers": float(np.mean([row["inliers"] for row in per_pair]))})
    return rows


def homography_table(results: dict[str, dict], auc_px) -> list[dict]:
    rows = []
    for name, result in results.items():
        for split, part in (("all", result), ("i", result["i"]), ("v", result["v"])):
            rows.append({"extractor": name, "split": split,
                         **{f"mma@{t}": part["mma"][str(t)] for t in (1, 3, 5, 10)},
                         **{f"auc@{t:g}": part[f"auc@{t:g}"] for t in auc_px},
                         "sequences": part["sequences"]})
    return rows


def format_table(rows: list[dict], columns) -> str:
    """Plain-text table; floats with one decimal."""
    header = [title for _, title in columns]
    body = [[f"{row[key]:.1f}" if isinstance(row[key], float) else str(row[key]) for key, _ in columns]
            for row in rows]
    widths = [max(len(cell) for cell in column) for column in zip(header, *body)]

    def line(cells) -> str:  # first column left-aligned, numbers right-aligned
        aligned = (cell.ljust(w) if k == 0 else cell.rjust(w)
                   for k, (cell, w) in enumerate(zip(cells, widths)))
        return "  ".join(aligned)

    return "\n".join(line(cells) for cells in [header, *body])


def write_pairs_csv(path: Path, results: dict[str, dict]) -> None:
    """One row per pose pair and extractor; infinite errors as "inf", failure as its kind."""
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=PAIR_CSV_COLUMNS)
    writer.writeheader()
    for name, result in results.items():
        for row in result["per_pair"]:
            failure = row["failure"]
            writer.writerow({"extractor": name, **{key: row[key] for key in PAIR_CSV_COLUMNS[1:-1]},
                             "failure": "" if failure is None else failure["kind"]})
    atomic_write(path, text.getvalue())
