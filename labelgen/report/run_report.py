"""Read OUT/report.json (written by `labelgen run`), tolerating older runs that lack fields."""
from __future__ import annotations

import json
from pathlib import Path

from ..errors import SchemaError
from ..output_layout import REPORT_FILE


def read_run_report(out_dir) -> dict:
    """OUT/report.json as a dict; {} when the run wrote none. Missing keys stay missing: readers use .get."""
    path = Path(out_dir) / REPORT_FILE
    if not path.is_file():
        return {}
    try:
        report = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError) as err:
        raise SchemaError(f"{REPORT_FILE} is unreadable: {err}", path=path, kind="bad_report",
                          hint="rerun `labelgen run` on the same output to rewrite it")
    if not isinstance(report, dict):
        raise SchemaError(f"{REPORT_FILE} holds a {type(report).__name__}, not an object", path=path,
                          kind="bad_report", hint="rerun `labelgen run` on the same output to rewrite it")
    return report
