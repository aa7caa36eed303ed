"""Evaluation: benchmark loaders, the one-pass runner, OpenCV peers, metrics under the field's conventions,
reports and plots. See ``docs/evaluation.md``.

Modules: :mod:`~bdtrack.evaluation.benchmarks` (``BENCHMARKS``), :mod:`~bdtrack.evaluation.runner`
(``evaluate``), :mod:`~bdtrack.evaluation.peers` (``OpenCVTracker``), :mod:`~bdtrack.evaluation.metrics`
(``score_sequence``, ``summarize``, ``CONVENTIONS``), :mod:`~bdtrack.evaluation.results` (result files),
:mod:`~bdtrack.evaluation.report` and :mod:`~bdtrack.evaluation.plots`; for the exit policies
:mod:`~bdtrack.evaluation.costs` (MACs per frame), :mod:`~bdtrack.evaluation.depth` (accuracy against depth
and speed, the comparison with fixed depth), :mod:`~bdtrack.evaluation.bootstrap` and
:mod:`~bdtrack.evaluation.calibrate` (the exit threshold, the gates' ROC AUC); speed:
:mod:`~bdtrack.evaluation.speed` (``bdtrack bench``, the ``track()`` step of ``bdtrack profile``).
"""
