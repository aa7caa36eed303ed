"""Evaluation: the one-pass runner, OpenCV peers, metrics under the field's conventions,
reports and plots. See ``docs/evaluation.md``. The benchmark loaders are datasets, in
:mod:`bdtrack.data.benchmarks` (``BENCHMARKS``).

``from bdtrack.evaluation import analyze`` scores result folders as ``bdtrack analyze`` does (a
:class:`~bdtrack.evaluation.analysis.Report`, whose methods write the tables and plots), and
``run_benchmark`` runs a tracker over a benchmark and writes its record as ``bdtrack eval`` does (a
:class:`~bdtrack.evaluation.eval_run.BenchmarkRun`). The names load on first use, so that importing one
module of the package does not import the others.

Modules: :mod:`~bdtrack.evaluation.runner` (``evaluate``), :mod:`~bdtrack.evaluation.peers` (``OpenCVTracker``),
:mod:`~bdtrack.evaluation.metrics` (``score_sequence``, ``summarize``, ``CONVENTIONS``),
:mod:`~bdtrack.evaluation.results` (result files),
:mod:`~bdtrack.evaluation.report` and :mod:`~bdtrack.evaluation.plots`, put together by
:mod:`~bdtrack.evaluation.analysis` (``analyze``, ``Report``); for the exit policies
:mod:`~bdtrack.evaluation.costs` (MACs per frame), :mod:`~bdtrack.evaluation.depth` (accuracy against depth
and speed, the comparison with fixed depth), :mod:`~bdtrack.evaluation.bootstrap` and
:mod:`~bdtrack.evaluation.calibrate` (the exit threshold, the gates' ROC AUC); speed:
:mod:`~bdtrack.evaluation.speed` (``bdtrack bench``, the ``track()`` step of ``bdtrack profile``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from bdtrack.utils.lazy import lazy_exports

# name → module that defines it
_LAZY = {
    "analyze": "bdtrack.evaluation.analysis",
    "Report": "bdtrack.evaluation.analysis",
    "run_benchmark": "bdtrack.evaluation.eval_run",
    "BenchmarkRun": "bdtrack.evaluation.eval_run",
}

__all__ = ["BenchmarkRun", "Report", "analyze", "run_benchmark"]

if TYPE_CHECKING:
    from bdtrack.evaluation.analysis import Report, analyze
    from bdtrack.evaluation.eval_run import BenchmarkRun, run_benchmark


__getattr__, __dir__ = lazy_exports("bdtrack.evaluation", _LAZY, globals())
