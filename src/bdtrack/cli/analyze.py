"""``bdtrack analyze RESULTS_DIR... --dataset NAME --root PATH``: tables and plots from result files.

Each ``--dataset`` pairs with the ``--root`` in the same position. Results are found as
``RESULTS_DIR/<dataset>/``, ``RESULTS_DIR/<tracker>/<dataset>/``, ``RESULTS_DIR/<tracker>/<param>/<dataset>/``
or, with one dataset, a flat ``RESULTS_DIR/<seq>.txt`` (see :mod:`bdtrack.evaluation.report`). Any
tracker's raw results in the standard format are scored the same way.

Writes to ``--out``: ``table.md`` (paper layout, details, attributes, per sequence), ``table.tex``, ``scores.json``,
``<dataset>_success.png`` / ``<dataset>_precision.png``, the same per attribute
(``<dataset>_<ATTR>_success.png``), ``<dataset>_cle_<seq>.png`` for ``--cle-sequence``, and
``<dataset>_exit_depths.png`` (the histogram of executed blocks) when the results carry exit files, and
for BDTrack results whose ``eval_run.json`` records the exit policy, ``<dataset>_depth_speed.png`` (AUC
against mean blocks and against FPS: the ``fixed:k`` runs as a curve, the dynamic policies as points)
with a table and a paired comparison against the curve in ``table.md`` (see
:mod:`bdtrack.evaluation.depth`). The command only reads its arguments: the scoring and the writing are
:func:`bdtrack.evaluation.analyze` and its :class:`~bdtrack.evaluation.analysis.Report`.
"""

from __future__ import annotations

import argparse

from bdtrack.cli.options import UsageError, add_command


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


def run(args: argparse.Namespace) -> int:
    from bdtrack.evaluation.analysis import analyze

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
    report = analyze(
        args.results,
        datasets,
        args.root or None,
        args.split or None,
        convention=args.convention,
        allow_missing=args.allow_missing,
    )
    tables = report.write_tables(args.out)
    plots = []
    if not args.no_plots:
        if args.cle_sequence and args.cle_sequence not in report.sequence_names:
            raise UsageError(f"--cle-sequence {args.cle_sequence!r} is in none of the scored results")
        plots = report.write_plots(args.out, args.cle_sequence)

    print(report.markdown())
    print(f"tables: {tables[0]}, {tables[1]}; scores: {tables[2]}")
    if plots:
        print(f"plots ({len(plots)}): {', '.join(str(p) for p in plots[:4])}{' ...' if len(plots) > 4 else ''}")
    return 0
