"""Loss log of a run: rows of floats per step, written as CSV and JSON, plotted as PNG."""
from __future__ import annotations

import csv
import json
from pathlib import Path

from ..errors import InputError
from ..io.jsonfile import read_json


class LossLog:
    """Rows {"step", "epoch", "lr", <loss terms>..., "total"}; `load(step)` restores a resumed run's rows."""

    CSV, JSON, PNG = "losses.csv", "losses.json", "losses.png"

    def __init__(self, run_dir: Path):
        self.run_dir = Path(run_dir)
        self.rows: list[dict] = []

    def append(self, row: dict) -> None:
        self.rows.append(row)

    def load(self, up_to_step: int) -> None:
        """Reload the rows a resumed run already logged, keeping those with step <= up_to_step."""
        path = self.run_dir / self.JSON
        rows = read_json(path, what=self.JSON, kind="bad_loss_log", missing_kind="bad_loss_log") if path.is_file() else []
        if not (isinstance(rows, list) and all(isinstance(r, dict) and isinstance(r.get("step"), int) for r in rows)):
            raise InputError("not a list of loss rows with a step each", path=path, kind="bad_loss_log",
                             hint="delete it to start the log afresh from the checkpoint's step")
        self.rows = [r for r in rows if r["step"] <= up_to_step]

    def write(self) -> None:
        if not self.rows:
            return
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / self.JSON).write_text(json.dumps(self.rows, indent=0))
        columns = list(dict.fromkeys(k for row in self.rows for k in row))
        with open(self.run_dir / self.CSV, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=columns)
            writer.writeheader()
            writer.writerows(self.rows)
        plot_losses(self.rows, self.run_dir / self.PNG)


def plot_losses(rows: list[dict], path: Path) -> None:
    """One curve per loss term against the step, log-scale y, saved as PNG (matplotlib Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["step"] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    for key in rows[0]:
        if key not in ("step", "epoch", "lr"):
            ax.plot(steps, [max(r.get(key, float("nan")), 1e-8) for r in rows], label=key)
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_yscale("log")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
