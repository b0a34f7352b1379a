"""Logs of a run: rows of floats per step appended to JSON lines and CSV (constant cost per row however long
the run), plotted as PNG at the end or on demand (`labelgen train plot RUN`)."""
from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from ..errors import InputError
from .files import append_or_nothing, replace_atomically


class RowLog:
    """Rows {"step": int, ...floats} of one kind (`name`: "losses" or "val") in RUN/name.jsonl and
    RUN/name.csv. `start(up_to_step)` keeps a resumed run's rows up to its checkpoint's step."""

    def __init__(self, run_dir: Path, name: str = "losses"):
        self.run_dir = Path(run_dir)
        self.jsonl, self.csv = self.run_dir / f"{name}.jsonl", self.run_dir / f"{name}.csv"
        self.columns: list[str] | None = None
        self.last: dict | None = None

    def read(self) -> list[dict]:
        """Every row on disk; a last line cut short (a crash mid-append) is left out."""
        if not self.jsonl.is_file():
            return []
        lines = self.jsonl.read_text(encoding="utf-8").splitlines()
        rows = []
        for number, line in enumerate(lines, start=1):
            try:
                row = json.loads(line)
            except ValueError:
                if number == len(lines):
                    break
                raise InputError(f"line {number} is not a JSON row", path=self.jsonl, kind="bad_loss_log",
                                 hint="delete the file to start the log afresh from the checkpoint's step") from None
            if not (isinstance(row, dict) and isinstance(row.get("step"), int)):
                raise InputError(f"line {number} is not a row with a step", path=self.jsonl, kind="bad_loss_log",
                                 hint="delete the file to start the log afresh from the checkpoint's step")
            rows.append(row)
        return rows

    def start(self, up_to_step: int = 0) -> None:
        """Rewrite both files (atomically) with the rows of steps <= up_to_step: none for a new run, the
        checkpoint's history for a resumed one (rows logged after its checkpoint are dropped)."""
        rows = [row for row in self.read() if row["step"] <= up_to_step] if up_to_step else []
        self.columns = list(dict.fromkeys(k for row in rows for k in row)) or None
        self.last = rows[-1] if rows else None
        text = "".join(json.dumps(row) + "\n" for row in rows)
        replace_atomically(self.jsonl, lambda f: f.write(text.encode()), f"writing {self.jsonl.name}")
        replace_atomically(self.csv, lambda f: f.write(self._csv_text(rows, header=True).encode()),
                           f"writing {self.csv.name}")

    def _csv_text(self, rows: list[dict], header: bool) -> str:
        if not rows:
            return ""
        if self.columns is None:
            self.columns = list(rows[0])
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=self.columns, extrasaction="ignore")
        if header:
            writer.writeheader()
        writer.writerows(rows)
        return buffer.getvalue()

    def append(self, rows: list[dict]) -> None:
        """Append rows to both files; a failed write (a full disk) leaves neither with a partial row."""
        if not rows:
            return
        header = self.columns is None
        csv_text = self._csv_text(rows, header)
        append_or_nothing(self.jsonl, "".join(json.dumps(row) + "\n" for row in rows).encode(),
                          f"appending to {self.jsonl.name}")
        append_or_nothing(self.csv, csv_text.encode(), f"appending to {self.csv.name}")
        self.last = rows[-1]


PNG = "losses.png"


def plot_run(run_dir: Path) -> Path:
    """RUN/losses.png from RUN/losses.jsonl (and the validation total of RUN/val.jsonl when there is one)."""
    run_dir = Path(run_dir)
    rows = RowLog(run_dir).read()
    if not rows:
        raise InputError("no loss rows to plot", path=run_dir / "losses.jsonl", kind="missing_loss_log",
                         hint="point at a training run directory (labelgen train --run-dir)")
    plot_losses(rows, run_dir / PNG, RowLog(run_dir, "val").read())
    return run_dir / PNG


NOT_PLOTTED = ("step", "epoch", "lr", "grad_norm", "samples_per_s")


def plot_losses(rows: list[dict], path: Path, val_rows: list[dict] = ()) -> None:
    """loss_figure saved as PNG."""
    import matplotlib.pyplot as plt

    fig = loss_figure(rows, val_rows)
    fig.savefig(path)
    plt.close(fig)


def loss_figure(rows: list[dict], val_rows: list[dict] = ()):
    """One curve per loss term against the step (integer ticks), log-scale y, and the validation total as
    points when given (matplotlib Agg figure)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    steps = [r["step"] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    for key in rows[0]:
        if key not in NOT_PLOTTED:
            ax.plot(steps, [max(r.get(key, float("nan")), 1e-8) for r in rows], label=key)
    val = [r for r in val_rows if "loss/total" in r]
    if val:
        ax.plot([r["step"] for r in val], [max(r["loss/total"], 1e-8) for r in val], "ko--", label="val total")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_yscale("log")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return fig
