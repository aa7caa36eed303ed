"""Result folders scored against their benchmarks, as ``bdtrack analyze`` does: :func:`analyze` gives a
:class:`Report`, whose methods give the tables and write them and the plots.

Example::

    from bdtrack.evaluation import analyze

    report = analyze(["results"], "uav123", roots="/data/UAV123")
    print(report.markdown())
    report.write_tables("analysis")  # table.md, table.tex, scores.json
    report.write_plots("analysis")  # success and precision plots, per attribute, exit depths

Results are found as ``RESULTS_DIR/<dataset>/``, ``RESULTS_DIR/<tracker>/<dataset>/``,
``RESULTS_DIR/<tracker>/<param>/<dataset>/`` or, with one dataset, a flat ``RESULTS_DIR/<seq>.txt`` (see
:mod:`bdtrack.evaluation.report`). For BDTrack results whose ``eval_run.json`` records the exit policy, the
report also compares the policies with the fixed-depth curve (:mod:`bdtrack.evaluation.depth`).
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import bdtrack.evaluation.depth as depth
import bdtrack.evaluation.report as report
from bdtrack.data.catalog import load_dataset
from bdtrack.evaluation.metrics import DEFAULT_CONVENTION, Convention, get_convention
from bdtrack.evaluation.report import TrackerScore
from bdtrack.utils.io import atomic_write_text

# Benchmark names as the papers' tables spell them.
DATASET_LABELS = {
    "uav123": "UAV123",
    "uav123_10fps": "UAV123@10fps",
    "uav20l": "UAV20L",
    "uavdt": "UAVDT",
    "visdrone2018": "VisDrone2018",
    "visdrone2019": "VisDrone2019",
    "dtb70": "DTB70",
    "uavtrack112": "UAVTrack112",
    "uavtrack112_l": "UAVTrack112_L",
    "otb100": "OTB100",
    "lasot_test": "LaSOT",
    "got10k_val": "GOT-10k val",
    "folder": "Custom",
}


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)


def _per_dataset(values: str | Path | Sequence[str | Path | None] | None, n: int, what: str) -> list:
    """One value per dataset: a single value is allowed for a single dataset, None means none for all."""
    if values is None:
        return [None] * n
    if isinstance(values, (str, Path)):
        values = [values]
    values = list(values)
    if len(values) != n:
        raise ValueError(f"{len(values)} {what} for {n} datasets; give one per dataset, in the same order")
    return values


@dataclass(frozen=True)
class Report:
    """The scores of every tracker found on every dataset, and the tables made from them.

    Attributes:
        convention: The scoring convention.
        datasets: The dataset names, in the order given.
        scores: One :class:`~bdtrack.evaluation.report.TrackerScore` per (tracker, dataset) found.
        policy_runs: Per dataset, the BDTrack runs whose exit policy ``eval_run.json`` records (may be empty).
        labels: The datasets' names in the tables.
    """

    convention: Convention
    datasets: tuple[str, ...]
    scores: list[TrackerScore]
    policy_runs: dict[str, list[depth.PolicyRun]]
    labels: dict[str, str]

    @property
    def sequence_names(self) -> set[str]:
        """The names of every scored sequence."""
        return {q.name for s in self.scores for q in s.sequences}

    def markdown(self) -> str:
        """``table.md``: the paper's table, per dataset the details, the attribute tables and every sequence's
        scores, the speed, and the exit policies against the fixed-depth curve where there are any."""
        labels, scores = self.labels, self.scores
        conv = self.convention
        parts = [
            f"# bdtrack analyze\n\nConvention: {conv.name} ({conv.description})\n",
            "## Precision (P@20) and success (AUC), percent\n",
            report.markdown_main(scores, list(self.datasets), labels),
        ]
        for d in self.datasets:
            parts += [f"\n## {labels[d]}: details\n", report.markdown_detail(scores, d)]
            for metric, title in (("auc", "success AUC"), ("precision_20", "precision P@20")):
                table = report.markdown_attributes(scores, d, metric)
                if table:
                    parts += [f"\n## {labels[d]}: {title} per attribute (sequences)\n", table]
            table = report.markdown_sequences(scores, d)
            if table:
                parts += [f"\n## {labels[d]}: per sequence, AUC / P@20\n", table]
        parts += ["\n## Speed\n", *(f"- {line}" for line in report.speed_lines(scores))]
        for d in (d for d in self.datasets if self.policy_runs[d]):
            parts += [f"\n## {labels[d]}: accuracy against depth and speed (BDTrack exit policies)\n"]
            parts += [depth.markdown_section(self.policy_runs[d])]
        if any(s.missing for s in scores):
            parts.append("\n(*) scored on the sequences that have results (--allow-missing)")
        return "\n".join(parts) + "\n"

    def latex(self) -> str:
        """``table.tex``: the paper's table in LaTeX."""
        return report.latex_main(self.scores, list(self.datasets), self.labels, self.convention.name) + "\n"

    def as_json(self) -> dict:
        """``scores.json``: every score, by tracker and dataset."""
        return report.as_json(self.scores)

    def write_tables(self, out: str | Path) -> list[Path]:
        """Writes ``table.md``, ``table.tex`` and ``scores.json`` into ``out``; returns their paths."""
        out = Path(out)
        paths = [out / "table.md", out / "table.tex", out / "scores.json"]
        atomic_write_text(paths[0], self.markdown())
        atomic_write_text(paths[1], self.latex())
        atomic_write_text(paths[2], json.dumps(self.as_json(), indent=1) + "\n")
        return paths

    def write_plots(self, out: str | Path, cle_sequence: str | None = None) -> list[Path]:
        """Writes the plots into ``out`` and returns their paths: ``<dataset>_success.png`` and
        ``<dataset>_precision.png``, the same per attribute (``<dataset>_<ATTR>_success.png``),
        ``<dataset>_exit_depths.png`` (the histogram of executed blocks) when the results carry exit files,
        ``<dataset>_depth_speed.png`` when there are exit-policy runs, and with ``cle_sequence`` the
        per-frame centre error of every tracker on that sequence (``<dataset>_cle_<seq>.png``).

        Raises:
            ValueError: ``cle_sequence`` is in none of the scored results.
        """
        from bdtrack.evaluation.plots import (
            plot_accuracy_cost,
            plot_center_error,
            plot_curves,
            plot_exit_histogram,
            tracker_colors,
        )

        hits = [(s, q) for s in self.scores for q in s.sequences if q.name == cle_sequence]
        if cle_sequence and not hits:
            raise ValueError(f"sequence {cle_sequence!r} (of the centre-error plot) is in none of the scored results")
        out, labels = Path(out), self.labels
        plots: list[Path] = []
        colors = tracker_colors(list(dict.fromkeys(s.tracker for s in self.scores)))
        for d in self.datasets:
            subset = [s for s in self.scores if s.dataset == d]
            if not subset:
                continue
            overall = {s.tracker: s.summary for s in subset}
            for kind, word in (("success", "Success"), ("precision", "Precision")):
                title = f"{word} plots of OPE on {labels[d]}"
                plots.append(plot_curves(overall, kind, title, out / f"{_slug(d)}_{kind}.png", colors))
            for attr in dict.fromkeys(a for s in subset for a in s.attributes):
                per = {s.tracker: s.attributes[attr] for s in subset if attr in s.attributes}
                n = next(iter(per.values())).sequences
                for kind, word in (("success", "Success"), ("precision", "Precision")):
                    title = f"{word} plots of OPE on {labels[d]} – {attr} ({n})"
                    plots.append(plot_curves(per, kind, title, out / f"{_slug(d)}_{_slug(attr)}_{kind}.png", colors))
            exits = {s.tracker: s.exits.histogram for s in subset if s.exits is not None and s.exits.frames}
            if exits:
                title = f"Exit depths on {labels[d]}"
                plots.append(plot_exit_histogram(exits, title, out / f"{_slug(d)}_exit_depths.png"))
            if self.policy_runs[d]:
                title = f"Accuracy against depth and speed on {labels[d]}"
                path = out / f"{_slug(d)}_depth_speed.png"
                plots.append(plot_accuracy_cost(*depth.plot_points(self.policy_runs[d]), title, path))
        if cle_sequence:
            d = hits[0][0].dataset
            errors = {s.tracker: q.center_error for s, q in hits if s.dataset == d}
            path = out / f"{_slug(d)}_cle_{_slug(cle_sequence)}.png"
            plots.append(plot_center_error(errors, cle_sequence, path, colors=colors))
        return plots


def analyze(
    results_dirs: str | Path | Sequence[str | Path],
    datasets: str | Sequence[str],
    roots: str | Path | Sequence[str | Path | None] | None = None,
    splits: str | Sequence[str | None] | None = None,
    *,
    convention: str = DEFAULT_CONVENTION,
    allow_missing: bool = False,
) -> Report:
    """Scores every tracker's results found under ``results_dirs`` on ``datasets``.

    Args:
        results_dirs: Results folders (one tracker's, several trackers', or flat; see the module docstring).
        datasets: Benchmark names (``uav123``, ``dtb70``, ...).
        roots: One dataset root per dataset, in the same order (None: ``$BDTRACK_DATA/<default folder>``).
        splits: One split per dataset (None: each one's first).
        convention: The scoring convention (:data:`~bdtrack.evaluation.metrics.CONVENTIONS`).
        allow_missing: Score trackers that lack some sequences on those they have.

    Raises:
        FileNotFoundError: No result files at all, or a tracker lacks sequences (without ``allow_missing``).
        ValueError: A dataset given twice, or not one root (split) per dataset.
    """
    if isinstance(results_dirs, (str, Path)):
        results_dirs = [results_dirs]
    names = [datasets] if isinstance(datasets, str) else list(datasets)
    if len(set(names)) != len(names):
        raise ValueError(f"dataset given twice: {names}")
    root_of = _per_dataset(roots, len(names), "roots")
    split_of = _per_dataset(splits, len(names), "splits")
    conv = get_convention(convention)
    found = report.discover([Path(r) for r in results_dirs], names)
    if not found:
        raise FileNotFoundError(
            f"no result files for {', '.join(names)} under {', '.join(str(r) for r in results_dirs)}"
        )
    sequences = {d: load_dataset(d, r, s) for d, r, s in zip(names, root_of, split_of, strict=True)}
    scores = [report.score_results(r, sequences[r.dataset], conv, allow_missing) for r in found]
    runs = {d: depth.policy_runs(scores, d) for d in names}
    return Report(conv, tuple(names), scores, runs, {d: DATASET_LABELS.get(d, d) for d in names})
