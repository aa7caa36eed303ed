"""OPE plots as PNG files (matplotlib, Agg backend): success and precision curves, centre error per frame.

Legends follow pytracking: ``Name [xx.x]`` in percent, AUC for success plots and P@20 for precision
plots, curves sorted by that number. Titles follow the MATLAB kits: "Success plots of OPE on UAV123",
"… – FM (28)" for an attribute subset.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from bdtrack.evaluation.metrics import PRECISION_THRESHOLDS, SUCCESS_THRESHOLDS, Summary
from bdtrack.utils.io import atomic_path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight")
    return path


def tracker_colors(names: list[str]) -> dict[str, str]:
    """One fixed colour per tracker, so a tracker looks the same in every plot of a report."""
    return {name: f"C{i % 10}" for i, name in enumerate(names)}


def plot_curves(
    curves: Mapping[str, Summary], kind: str, title: str, path: str | Path, colors: Mapping[str, str] | None = None
) -> Path:
    """Success (``kind="success"``) or precision (``"precision"``) curves of several trackers in one PNG."""
    plt = _pyplot()
    if kind == "success":
        x, key, score, xlabel, ylabel = SUCCESS_THRESHOLDS, "success", "auc", "Overlap threshold", "Success rate"
    elif kind == "precision":
        x, key, score, xlabel, ylabel = (
            PRECISION_THRESHOLDS,
            "precision",
            "precision_20",
            "Location error threshold (pixels)",
            "Precision",
        )
    else:
        raise ValueError(f"plot kind {kind!r} is not success or precision")
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    ranked = sorted(curves.items(), key=lambda kv: -getattr(kv[1], score))
    for i, (name, summary) in enumerate(ranked):
        ax.plot(
            x,
            getattr(summary, key),
            linewidth=2 if i == 0 else 1.4,
            linestyle="-" if i < 10 else "--",
            label=f"{name} [{100 * getattr(summary, score):.1f}]",
        )
    ax.set_xlim(x[0], x[-1])
    ax.set_ylim(0, 1.0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower left" if kind == "success" else "lower right", fontsize=8)
    try:
        return _save(fig, Path(path))
    finally:
        plt.close(fig)


def plot_center_error(
    errors: Mapping[str, np.ndarray],
    sequence: str,
    path: str | Path,
    threshold: float = 20.0,
    colors: Mapping[str, str] | None = None,
) -> Path:
    """Centre location error per frame of each tracker on one sequence (gaps where the GT is invalid)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 3.2))
    colors = colors or tracker_colors(list(errors))
    for name, err in errors.items():
        err = np.asarray(err, dtype=np.float64)
        ax.plot(np.arange(1, len(err) + 1), err, color=colors.get(name), linewidth=1.2, label=name)
    ax.axhline(threshold, color="gray", linestyle=":", linewidth=1, label=f"{threshold:g} px")
    ax.set_xlabel("Frame")
    ax.set_ylabel("Centre location error (pixels)")
    ax.set_title(f"Centre location error on {sequence}")
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    try:
        return _save(fig, Path(path))
    finally:
        plt.close(fig)


def plot_exit_histogram(histograms: Mapping[str, Mapping[int, int]], title: str, path: str | Path) -> Path:
    """Share of tracked frames per executed block count, one bar group per tracker."""
    plt = _pyplot()
    depths = sorted({d for h in histograms.values() for d in h})
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    width = 0.8 / max(len(histograms), 1)
    for i, (name, hist) in enumerate(histograms.items()):
        total = sum(hist.values()) or 1
        shares = [hist.get(d, 0) / total for d in depths]
        mean = sum(d * n for d, n in hist.items()) / total
        xs = [d - 0.4 + width * (i + 0.5) for d in depths]
        ax.bar(xs, shares, width=width, label=f"{name} [mean {mean:.2f}]")
    ax.set_xticks(depths)
    ax.set_xlabel("Transformer blocks executed")
    ax.set_ylabel("Share of frames")
    ax.set_ylim(0, 1.0)
    ax.set_title(title)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    try:
        return _save(fig, Path(path))
    finally:
        plt.close(fig)


def plot_accuracy_cost(
    curves: Mapping[str, Sequence[tuple[str, float, float, float]]],
    points: Sequence[tuple[str, float, float, float]],
    title: str,
    path: str | Path,
) -> Path:
    """Success AUC against mean executed blocks (left) and against FPS (right), in one PNG.

    Args:
        curves: Per curve name, its (label, mean blocks, FPS, AUC) points (the ``fixed:k`` runs, labelled k),
            drawn as a line in the order given.
        points: (label, mean blocks, FPS, AUC) of each dynamic policy, drawn as a labelled marker.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10.4, 4.2), sharey=True)
    for ax, col, xlabel in ((axes[0], 1, "Mean executed blocks"), (axes[1], 2, "FPS (frames / tracker time)")):
        for i, (name, pts) in enumerate(curves.items()):
            usable = [p for p in pts if np.isfinite(p[col])]
            if not usable:
                continue
            ax.plot([p[col] for p in usable], [100 * p[3] for p in usable], "-o", color=f"C{i}", label=name, ms=4)
            for p in usable:
                ax.annotate(p[0], (p[col], 100 * p[3]), textcoords="offset points", xytext=(3, -10), fontsize=7)
        for j, p in enumerate(pt for pt in points if np.isfinite(pt[col])):
            ax.plot([p[col]], [100 * p[3]], "*", ms=11, color=f"C{(len(curves) + j) % 10}", label=p[0])
        ax.set_xlabel(xlabel)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("Success AUC (%)")
    axes[1].legend(fontsize=7, loc="best")
    fig.suptitle(title)
    try:
        return _save(fig, Path(path))
    finally:
        plt.close(fig)
