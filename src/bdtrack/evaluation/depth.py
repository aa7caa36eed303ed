"""Accuracy against depth and speed: the ``fixed:k`` runs of one network as a curve, its dynamic exit
policies (``dynamic``, ``patience:t``, ``confidence:s``) as points, and each dynamic policy compared with
that curve at the same mean depth.

A results folder takes part when its ``eval_run*.json`` says it is BDTrack under an exit policy
(:func:`bdtrack.evaluation.results.read_run_record`) and it has exit files. ``full`` is the curve's point
at the network's depth. Runs belong to one network when their weights fingerprints agree (the weights
``bdtrack calibrate`` writes share the fingerprint of the weights it read), else when they name the same
weights file.

The comparison (:func:`compare_with_curve`) is paired by sequence: for each sequence, the curve's AUC at
that sequence's mean depth under the policy, interpolated linearly between the two neighbouring fixed
depths, against the policy's AUC on that sequence; a paired bootstrap over the sequences gives the
interval of the mean difference. A sequence whose mean depth lies outside the curve's depths is left out
(and counted), not extrapolated.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bdtrack.config import parse_exit_policy
from bdtrack.evaluation.bootstrap import paired_bootstrap
from bdtrack.evaluation.report import TrackerScore, _num, _pct

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PolicyRun:
    """One BDTrack results folder under a known exit policy.

    Attributes:
        score: Its scores (with ``run`` and ``exits``).
        kind: ``fixed`` (``full`` included), ``dynamic``, ``patience`` or ``confidence``.
        depth: Blocks per frame of a fixed run, else None.
    """

    score: TrackerScore
    kind: str
    depth: int | None

    @property
    def tracker(self) -> str:
        return self.score.tracker

    @property
    def policy(self) -> str:
        assert self.score.run is not None
        return self.score.run.exit_policy

    @property
    def network(self) -> str:
        assert self.score.run is not None
        return self.score.run.network

    @property
    def label(self) -> str:
        return f"{self.tracker} ({self.policy})"


def policy_runs(scores: list[TrackerScore], dataset: str) -> list[PolicyRun]:
    """The BDTrack runs on ``dataset`` with a run record and exit files: fixed runs first, by network and
    depth, then the dynamic policies in the order given."""
    fixed, dynamic = [], []
    for s in scores:
        if s.dataset != dataset or s.run is None or s.exits is None:
            continue
        kind, k = parse_exit_policy(s.run.exit_policy)
        cfg = s.run.model_config
        if kind == "full":
            fixed.append(PolicyRun(s, "fixed", cfg.depth if cfg else max(s.exits.histogram)))
        elif kind == "fixed":
            fixed.append(PolicyRun(s, "fixed", min(int(k), cfg.depth) if cfg else int(k)))
        else:
            dynamic.append(PolicyRun(s, kind, None))
    fixed.sort(key=lambda r: (r.network, r.depth))
    return fixed + dynamic


def fixed_curve(runs: list[PolicyRun], network: str) -> list[PolicyRun]:
    """The fixed runs of ``network``, one per depth (the first listed where two share a depth), by depth."""
    by_depth: dict[int, PolicyRun] = {}
    for r in runs:
        if r.kind != "fixed" or r.network != network:
            continue
        assert r.depth is not None
        if r.depth in by_depth:
            log.warning(
                "%s and %s both run %d blocks of one network; the curve uses %s",
                by_depth[r.depth].tracker,
                r.tracker,
                r.depth,
                by_depth[r.depth].tracker,
            )
            continue
        by_depth[r.depth] = r
    return [by_depth[k] for k in sorted(by_depth)]


def interpolate_curve(depths: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Per-column linear interpolation of a curve sampled at ``depths``.

    Args:
        depths: (K,) increasing depths of the curve.
        values: (K, S) the curve's value at each depth for each of S sequences.
        at: (S,) the depth to read each sequence's curve at.

    Returns:
        (S,) the interpolated values; NaN where ``at`` lies outside [depths[0], depths[-1]].
    """
    if np.ndim(depths) != 1 or len(depths) < 1 or np.any(np.diff(depths) <= 0):
        raise ValueError(f"curve depths {np.asarray(depths).tolist()} must be increasing")
    depths = np.asarray(depths, np.float64)
    values = np.asarray(values, np.float64)
    at = np.asarray(at, np.float64)
    if values.shape != (len(depths), len(at)):
        raise ValueError(f"curve values have shape {values.shape}; expected {(len(depths), len(at))}")
    out = np.array([np.interp(a, depths, values[:, j]) for j, a in enumerate(at)])
    out[(at < depths[0]) | (at > depths[-1])] = np.nan
    return out


@dataclass(frozen=True)
class CurveComparison:
    """A dynamic policy against the fixed-depth curve at its per-sequence mean depth.

    Attributes:
        tracker / policy: The dynamic run.
        depths: The curve's fixed depths.
        sequences: Sequences compared.
        outside: Sequences left out: their mean depth lies outside the curve's depths.
        mean_depth: Mean over the compared sequences of their mean depth.
        auc / curve_auc: Mean AUC (fractions) of the policy and of the interpolated curve.
        diff / lo / hi: Mean AUC difference, policy − curve, and its 95 % bootstrap interval, in points.
        wins: Sequences where the policy is ahead.
    """

    tracker: str
    policy: str
    depths: tuple[int, ...]
    sequences: int
    outside: tuple[str, ...]
    mean_depth: float
    auc: float
    curve_auc: float
    diff: float
    lo: float
    hi: float
    wins: int


def compare_with_curve(
    run: PolicyRun, curve: list[PolicyRun], resamples: int = 10000, seed: int = 0
) -> CurveComparison | None:
    """``run`` against ``curve`` (:func:`fixed_curve`), paired by sequence; None (logged) when the curve has
    fewer than two depths or fewer than two sequences can be compared."""
    if len(curve) < 2:
        log.info(
            "%s: no fixed-depth curve of its network to compare with (fixed runs at %d depths)", run.label, len(curve)
        )
        return None
    assert run.score.exits is not None
    depth_of = run.score.exits.per_sequence
    auc_of = [{q.name: q.auc for q in r.score.sequences} for r in curve]
    own = {q.name: q.auc for q in run.score.sequences}
    names = [n for n in own if n in depth_of and all(n in a for a in auc_of)]
    depths = np.array([r.depth for r in curve], np.float64)
    at = np.array([depth_of[n] for n in names])
    interp = interpolate_curve(depths, np.array([[a[n] for n in names] for a in auc_of]), at)
    inside = np.isfinite(interp)
    kept = [n for n, ok in zip(names, inside, strict=True) if ok]
    outside = tuple(n for n, ok in zip(names, inside, strict=True) if not ok)
    if len(kept) < 2:
        log.info("%s: %d sequences lie within the fixed curve's depths; at least 2 are needed", run.label, len(kept))
        return None
    mine = np.array([own[n] for n in kept]) * 100
    theirs = interp[inside] * 100
    b = paired_bootstrap(mine, theirs, resamples, seed)
    return CurveComparison(
        tracker=run.tracker,
        policy=run.policy,
        depths=tuple(int(d) for d in depths),
        sequences=len(kept),
        outside=outside,
        mean_depth=float(at[inside].mean()),
        auc=float(mine.mean() / 100),
        curve_auc=float(theirs.mean() / 100),
        diff=b["diff"],
        lo=b["lo"],
        hi=b["hi"],
        wins=b["wins"],
    )


def comparisons(runs: list[PolicyRun], resamples: int = 10000, seed: int = 0) -> list[CurveComparison]:
    """Every dynamic run against the fixed curve of its own network, where it has one."""
    out = []
    for r in runs:
        if r.kind != "fixed":
            c = compare_with_curve(r, fixed_curve(runs, r.network), resamples, seed)
            if c is not None:
                out.append(c)
    return out


def markdown_policies(runs: list[PolicyRun]) -> str:
    """Policy, AUC, P@20, mean blocks, head calls, GMACs/frame and FPS (frames / time) of each run."""
    lines = [
        "| Tracker | Policy | AUC | P@20 | Mean blocks | Head calls | GMACs/frame | FPS |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in runs:
        s, e = r.score, r.score.exits
        assert e is not None
        lines.append(
            f"| {s.tracker} | {r.policy} | {_pct(s.summary.auc)} | {_pct(s.summary.precision_20)} | "
            f"{_num(e.mean, 2)} | {_num(e.head_calls, 2)} | {_num(s.gmacs, 3)} | {_num(s.speed.fps)} |"
        )
    return "\n".join(lines)


def comparison_line(c: CurveComparison) -> str:
    k = ", ".join(map(str, c.depths))
    line = (
        f"{c.tracker} ({c.policy}) against the fixed-depth curve (k = {k}) at each sequence's mean depth "
        f"(mean {c.mean_depth:.2f}): AUC {100 * c.auc:.1f} vs {100 * c.curve_auc:.1f}, {c.diff:+.2f} points, "
        f"95 % interval [{c.lo:+.2f}, {c.hi:+.2f}] (paired bootstrap over {c.sequences} sequences); "
        f"ahead on {c.wins}/{c.sequences}"
    )
    if c.outside:
        line += f"; {len(c.outside)} sequence(s) outside the curve's depths left out ({', '.join(c.outside[:3])}"
        line += " …)" if len(c.outside) > 3 else ")"
    return line


def markdown_section(runs: list[PolicyRun], resamples: int = 10000, seed: int = 0) -> str:
    """The table of :func:`markdown_policies`, then one line per comparison with the fixed curve."""
    lines = [markdown_policies(runs)]
    found = comparisons(runs, resamples, seed)
    if found:
        lines += ["", *(f"- {comparison_line(c)}" for c in found)]
    return "\n".join(lines)


def plot_points(runs: list[PolicyRun]) -> tuple[dict[str, list[tuple[str, float, float, float]]], list]:
    """(curves, points) for :func:`bdtrack.evaluation.plots.plot_accuracy_cost`: one curve of
    (label, mean blocks, FPS, AUC) per network with fixed runs, one point per dynamic run."""
    curves: dict[str, list[tuple[str, float, float, float]]] = {}
    networks = list(dict.fromkeys(r.network for r in runs if r.kind == "fixed"))
    for i, network in enumerate(networks):
        curve = fixed_curve(runs, network)
        weights = curve[0].score.run.weights
        name = "fixed:k" if len(networks) == 1 else f"fixed:k, {Path(weights).name if weights else 'bundled'}"
        curves[name if name not in curves else f"{name} ({i + 1})"] = [
            (f"{r.depth}", r.score.exits.mean, r.score.speed.fps, r.score.summary.auc) for r in curve
        ]
    points = [
        (r.label, r.score.exits.mean, r.score.speed.fps, r.score.summary.auc)
        for r in runs
        if r.kind != "fixed" and math.isfinite(r.score.summary.auc)
    ]
    return curves, points
