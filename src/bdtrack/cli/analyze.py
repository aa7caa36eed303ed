"""``bdtrack analyze RESULTS_DIR... --dataset NAME --root PATH``: tables and plots from result files.

Each ``--dataset`` pairs with the ``--root`` in the same position. Results are found as
``RESULTS_DIR/<dataset>/``, ``RESULTS_DIR/<tracker>/<dataset>/``, ``RESULTS_DIR/<tracker>/<param>/<dataset>/``
or, with one dataset, a flat ``RESULTS_DIR/<seq>.txt`` (see :mod:`bdtrack.evaluation.report`). Any
tracker's raw results in the standard format are scored the same way.

Writes to ``--out``: ``table.md`` (paper layout, details, attributes), ``table.tex``, ``scores.json``,
``<dataset>_success.png`` / ``<dataset>_precision.png``, the same per attribute
(``<dataset>_<ATTR>_success.png``), ``<dataset>_cle_<seq>.png`` for ``--cle-sequence``, and
``<dataset>_exit_depths.png`` (the histogram of executed blocks) when the results carry exit files, and
for BDTrack results whose ``eval_run.json`` records the exit policy, ``<dataset>_depth_speed.png`` (AUC
against mean blocks and against FPS: the ``fixed:k`` runs as a curve, the dynamic policies as points)
with a table and a paired comparison against the curve in ``table.md`` (see
:mod:`bdtrack.evaluation.depth`).
"""

from __future__ import annotations

import argparse
import re

from bdtrack.cli.options import UsageError, add_command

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


def add_parser(sub: argparse._SubParsersAction) -> None:
    from bdtrack.evaluation.metrics import CONVENTIONS, DEFAULT_CONVENTION

    p = add_command(
        sub,
        "analyze",
        help="score result folders: paper-layout tables, attribute tables, plots",
        description="Score the pytracking-style result files that 'bdtrack eval' (or another tracker) wrote "
        "against each benchmark's ground truth: success AUC and precision per tracker, per-attribute tables, "
        "success and precision plots, written to --out.",
        examples=[
            "bdtrack analyze results --dataset uav123 --root /data/UAV123 --out analysis",
            "bdtrack analyze results/bdtrack results/opencv-csrt --dataset dtb70 --root /data/DTB70 --no-plots",
        ],
    )
    p.add_argument("results", nargs="+", help="results folders (one tracker's, several trackers', or flat)")
    p.add_argument("--dataset", action="append", required=True, help="benchmark name; repeat for several")
    p.add_argument("--root", action="append", default=[], help="dataset root, one per --dataset, in order")
    p.add_argument("--split", action="append", default=[], help="split per --dataset (default: each one's first)")
    p.add_argument(
        "--convention",
        default=DEFAULT_CONVENTION,
        choices=sorted(CONVENTIONS),
        help=f"scoring convention (default {DEFAULT_CONVENTION}: the BDTrack group's)",
    )
    p.add_argument("--out", default="analysis", help="folder for tables and plots (default: analysis)")
    p.add_argument("--cle-sequence", help="plot the per-frame centre error of every tracker on this sequence")
    p.add_argument("--allow-missing", action="store_true", help="score trackers that lack some sequences")
    p.add_argument("--no-plots", action="store_true", help="tables only")
    p.set_defaults(func=run)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from bdtrack.data.registry import get_dataset, resolve_root
    from bdtrack.evaluation import depth, report
    from bdtrack.evaluation.metrics import get_convention
    from bdtrack.utils.io import atomic_write_text

    datasets = list(dict.fromkeys(args.dataset))
    if len(datasets) != len(args.dataset):
        raise UsageError(f"--dataset given twice: {args.dataset}")
    if args.root and len(args.root) != len(datasets):
        raise UsageError(
            f"{len(args.root)} --root for {len(datasets)} --dataset; give one root per dataset "
            "in the same order, or none to use $BDTRACK_DATA"
        )
    if args.split and len(args.split) != len(datasets):
        raise UsageError(f"{len(args.split)} --split for {len(datasets)} --dataset")
    conv = get_convention(args.convention)
    found = report.discover([Path(r) for r in args.results], datasets)
    if not found:
        raise FileNotFoundError(f"no result files for {', '.join(datasets)} under {', '.join(args.results)}")

    sequences = {}
    for i, name in enumerate(datasets):
        spec = get_dataset(name)
        root = resolve_root(spec, args.root[i] if args.root else None)
        split = args.split[i] if args.split else spec.splits[0]
        sequences[name] = spec.load(root, split)
    scores = [report.score_results(r, sequences[r.dataset], conv, args.allow_missing) for r in found]
    labels = {d: DATASET_LABELS.get(d, d) for d in datasets}

    out = Path(args.out)
    header = f"Convention: {conv.name} ({conv.description})"
    parts = [
        f"# bdtrack analyze\n\n{header}\n",
        "## Precision (P@20) and success (AUC), percent\n",
        report.markdown_main(scores, datasets, labels),
    ]
    for d in datasets:
        parts += [f"\n## {labels[d]}: details\n", report.markdown_detail(scores, d)]
        for metric, title in (("auc", "success AUC"), ("precision_20", "precision P@20")):
            table = report.markdown_attributes(scores, d, metric)
            if table:
                parts += [f"\n## {labels[d]}: {title} per attribute (sequences)\n", table]
    parts += ["\n## Speed\n", *(f"- {line}" for line in report.speed_lines(scores))]
    runs = {d: depth.policy_runs(scores, d) for d in datasets}
    for d in (d for d in datasets if runs[d]):
        parts += [f"\n## {labels[d]}: accuracy against depth and speed (BDTrack exit policies)\n"]
        parts += [depth.markdown_section(runs[d])]
    if any(s.missing for s in scores):
        parts.append("\n(*) scored on the sequences that have results (--allow-missing)")
    markdown = "\n".join(parts) + "\n"
    atomic_write_text(out / "table.md", markdown)
    atomic_write_text(out / "table.tex", report.latex_main(scores, datasets, labels, conv.name) + "\n")
    atomic_write_text(out / "scores.json", json.dumps(report.as_json(scores), indent=1) + "\n")

    plots: list[Path] = []
    if not args.no_plots:
        from bdtrack.evaluation.plots import (
            plot_accuracy_cost,
            plot_center_error,
            plot_curves,
            plot_exit_histogram,
            tracker_colors,
        )

        colors = tracker_colors(list(dict.fromkeys(s.tracker for s in scores)))
        for d in datasets:
            subset = [s for s in scores if s.dataset == d]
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
            if runs[d]:
                title = f"Accuracy against depth and speed on {labels[d]}"
                path = out / f"{_slug(d)}_depth_speed.png"
                plots.append(plot_accuracy_cost(*depth.plot_points(runs[d]), title, path))
        if args.cle_sequence:
            hits = [(s, q) for s in scores for q in s.sequences if q.name == args.cle_sequence]
            if not hits:
                raise UsageError(f"--cle-sequence {args.cle_sequence!r} is in none of the scored results")
            d = hits[0][0].dataset
            errors = {s.tracker: q.center_error for s, q in hits if s.dataset == d}
            path = out / f"{_slug(d)}_cle_{_slug(args.cle_sequence)}.png"
            plots.append(plot_center_error(errors, args.cle_sequence, path, colors=colors))

    print(markdown)
    print(f"tables: {out / 'table.md'}, {out / 'table.tex'}; scores: {out / 'scores.json'}")
    if plots:
        print(f"plots ({len(plots)}): {', '.join(str(p) for p in plots[:4])}{' ...' if len(plots) > 4 else ''}")
    return 0
