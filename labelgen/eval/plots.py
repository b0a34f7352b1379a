"""Evaluation figures as PNG files (matplotlib Figure, Agg): the cumulative pose error curve and MMA against
the pixel threshold, one curve per extractor; the reconstruction's track-length histogram and localization's
accuracy shares, one bar series per extractor."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..files.atomic import atomic_open
from .metrics import AUC_THRESHOLDS, MMA_THRESHOLDS, SPLITS


def pose_curve_png(path: Path, errors: dict[str, list[float]], max_deg: float = 30.0) -> None:
    """Percent of pairs with pose error <= x degrees, x in [0, max_deg]; errors: name -> (N,) degrees."""
    fig = Figure(figsize=(6.0, 4.0), dpi=100, layout="constrained")
    ax = fig.subplots()
    for name, values in errors.items():
        values = np.sort(np.asarray(values, np.float64))  # inf (failures) sorts last and is never reached
        shown = values[values <= max_deg]
        x = np.r_[0.0, shown, max_deg]
        y = 100.0 * np.r_[0.0, np.arange(1, len(shown) + 1), len(shown)] / max(len(values), 1)
        ax.step(x, y, where="post", label=name)
    for threshold in AUC_THRESHOLDS:
        ax.axvline(threshold, color="0.6", linestyle="--", linewidth=0.8)
    ax.set_xlim(0, max_deg)
    ax.set_ylim(0, 100)
    ax.set_xlabel("pose error (max of rotation and translation angle), degrees")
    ax.set_ylabel("pairs with smaller error, %")
    ax.set_title("relative pose: cumulative error")
    _save(fig, ax, path, "lower right")


def mma_png(path: Path, results: dict[str, dict]) -> None:
    """MMA (percent) against the threshold 1..10 px, panels overall / illumination / viewpoint."""
    fig = Figure(figsize=(12.0, 3.8), dpi=100, layout="constrained")
    axes = fig.subplots(1, 3, sharey=True)
    panels = (("overall", None), *((title, split) for split, title in SPLITS.items()))
    for ax, (title, split) in zip(axes, panels):
        parts = {name: result if split is None else result[split] for name, result in results.items()}
        for name, part in parts.items():
            ax.plot(MMA_THRESHOLDS, [part["mma"][str(t)] for t in MMA_THRESHOLDS], marker="o", markersize=3,
                    label=name)
        ax.set_title(f"{title} ({next(iter(parts.values()))['sequences']} sequences)")
        ax.set_xlabel("threshold, px")
        ax.set_xticks(MMA_THRESHOLDS)
        ax.set_xlim(1, MMA_THRESHOLDS[-1])
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("MMA, %")
    axes[0].legend(loc="lower right", fontsize=8)
    with atomic_open(path) as handle:
        fig.savefig(handle, format="png")



def _grouped_bars(ax, series: dict[str, list[float]], positions: np.ndarray) -> None:
    """One bar per position and series, the series side by side around each position."""
    width = 0.8 / max(len(series), 1)
    for k, (name, values) in enumerate(series.items()):
        ax.bar(positions + (k - (len(series) - 1) / 2) * width, values, width=width, label=name)


def _save(fig, ax, path: Path, legend: str) -> None:
    ax.legend(loc=legend, fontsize=8)
    with atomic_open(path) as handle:
        fig.savefig(handle, format="png")


def track_length_png(path: Path, histograms: dict[str, dict[int, int]]) -> None:
    """Histogram of the 3D points' track lengths (images observing each point), one bar series per extractor;
    histograms: name -> {track length: points}."""
    fig = Figure(figsize=(6.0, 4.0), dpi=100, layout="constrained")
    ax = fig.subplots()
    lengths = sorted({length for counts in histograms.values() for length in counts}) or [2]
    _grouped_bars(ax, {name: [counts.get(length, 0) for length in lengths] for name, counts in histograms.items()},
                  np.array(lengths, np.float64))
    ax.set_xticks(lengths)
    ax.set_xlabel("track length (images observing the point)")
    ax.set_ylabel("3D points")
    ax.set_title("reconstruction: track lengths")
    _save(fig, ax, path, "upper right")


def accuracy_bars_png(path: Path, shares: dict[str, dict[str, float]], title: str) -> None:
    """Grouped bars of the localisation accuracy shares (percent); shares: name -> {threshold label: % or None
    (no truth: no bar)}."""
    fig = Figure(figsize=(6.0, 4.0), dpi=100, layout="constrained")
    ax = fig.subplots()
    labels = list(next(iter(shares.values()), {}))
    _grouped_bars(ax, {name: [values[label] or 0.0 for label in labels] for name, values in shares.items()},
                  np.arange(len(labels), dtype=np.float64))
    ax.set_xticks(np.arange(len(labels)), labels)
    ax.set_ylim(0, 100)
    ax.set_xlabel("threshold (position, rotation)")
    ax.set_ylabel("queries localised within, %")
    ax.set_title(title)
    _save(fig, ax, path, "lower right")
