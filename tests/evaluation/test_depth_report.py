"""Accuracy against depth: the fixed-depth curve, its interpolation, the paired comparison and analyze's section."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
from tests.conftest import tiny_model_config
from tests.evaluation.eval_layouts import moving_square_benchmark

from bdtrack.cli import analyze
from bdtrack.config import to_dict
from bdtrack.data.benchmarks import BENCHMARKS
from bdtrack.evaluation import depth, report
from bdtrack.evaluation import results as rf
from bdtrack.evaluation.bootstrap import paired_bootstrap
from bdtrack.evaluation.costs import stage_macs
from bdtrack.evaluation.metrics import score_sequence


def test_interpolation_between_the_two_neighbouring_depths():
    depths = np.array([7, 9, 12])
    values = np.array([[0.40, 0.50, 0.30, 0.2], [0.60, 0.70, 0.60, 0.2], [0.90, 0.80, 0.90, 0.2]])
    got = depth.interpolate_curve(depths, values, np.array([8.0, 12.0, 10.5, 6.5]))
    np.testing.assert_allclose(got[:3], [0.50, 0.80, 0.75], rtol=0, atol=1e-12)
    assert np.isnan(got[3])  # below the shallowest fixed run: left out, not extrapolated
    with pytest.raises(ValueError, match=r"curve depths \[9, 7\] must be increasing"):
        depth.interpolate_curve(np.array([9, 7]), values[:2], np.zeros(4))


def test_paired_bootstrap_by_hand():
    r = paired_bootstrap(np.array([3.0, 3.0, 3.0]), np.array([1.0, 1.0, 1.0]))
    assert (r["diff"], r["lo"], r["hi"], r["wins"], r["sd"]) == (2.0, 2.0, 2.0, 3, 0.0)
    r = paired_bootstrap(np.array([1.0, 2.0, 3.0, 0.0]), np.zeros(4))
    assert r["diff"] == 1.5 and r["wins"] == 3 and r["sd"] == pytest.approx(np.sqrt(1.25))
    assert 0.0 <= r["lo"] < 1.5 < r["hi"] <= 3.0
    with pytest.raises(ValueError, match="at least 2 paired values"):
        paired_bootstrap(np.array([1.0]), np.array([0.0]))


NAMES = ("s1", "s2", "s3", "s4")
# Mean blocks per sequence of the dynamic run: between 7 and 9, at 9, at 12, and below the curve.
DYNAMIC_EXITS = {"s1": [7, 9, 7, 9, 8], "s2": [9] * 5, "s3": [12] * 5, "s4": [6, 7, 6, 7, 6]}


def _write_run(results, name, gt, shift, policy, exits, network="net1", cfg=None):
    folder = results / name / "uav123"
    for seq, boxes in gt.items():
        pred = boxes.copy()
        pred[1:, 0] += shift  # every tracked frame off by `shift` px: IoU (40 − s) / (40 + s)
        e = exits[seq] if isinstance(exits, dict) else [exits] * (len(boxes) - 1)
        rf.write_sequence(folder, seq, pred, [0.01] * len(boxes), exits=[0, *e])
    cfg = cfg or tiny_model_config(depth=12, n_enf=7)
    record = {
        "tracker_spec": {"kind": "bdtrack", "weights": f"{network}.safetensors"},
        "exit_policy": policy,
        "model_config": to_dict(cfg),
        "weights_fingerprint": network,
    }
    (folder / "eval_run.json").write_text(json.dumps(record))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("depth")
    gt = moving_square_benchmark(tmp / "bench", names=NAMES, n=6)
    results = tmp / "results"
    _write_run(results, "fixed7", gt, 12, "fixed:7", 7)
    _write_run(results, "fixed9", gt, 6, "fixed:9", 9)
    _write_run(results, "full", gt, 0, "full", 12)
    _write_run(results, "other9", gt, 30, "fixed:9", 9, network="net2")  # another network: not on the curve
    _write_run(results, "deem", gt, 3, "dynamic", DYNAMIC_EXITS)
    return tmp, gt, results


def _auc(gt, shift):
    pred = gt.copy()
    pred[1:, 0] += shift
    return score_sequence(pred, gt).auc


def test_comparison_with_the_fixed_curve_by_hand(runs):
    tmp, gt, results = runs
    sequences = BENCHMARKS["uav123"].load(tmp / "bench", "UAV123")
    scores = [report.score_results(r, sequences) for r in report.discover([results], ["uav123"])]
    found = depth.policy_runs(scores, "uav123")
    assert [(r.tracker, r.kind, r.depth) for r in found] == [
        ("fixed7", "fixed", 7),
        ("fixed9", "fixed", 9),
        ("full", "fixed", 12),
        ("other9", "fixed", 9),
        ("deem", "dynamic", None),
    ]
    assert [r.tracker for r in depth.fixed_curve(found, "net1")] == ["fixed7", "fixed9", "full"]
    (c,) = depth.comparisons(found)
    # s1 runs 8 blocks on average: halfway between fixed:7 and fixed:9; s2 at 9; s3 at 12; s4 (6.4) left out.
    a7, a9, a12, dyn = (_auc(gt["s1"], s) for s in (12, 6, 0, 3))
    mine = np.array([dyn, dyn, dyn]) * 100
    curve = np.array([(a7 + a9) / 2, a9, a12]) * 100
    assert c.outside == ("s4",) and c.sequences == 3 and c.depths == (7, 9, 12)
    assert c.mean_depth == pytest.approx((8 + 9 + 12) / 3)
    assert c.diff == pytest.approx((mine - curve).mean()) and c.wins == int(((mine - curve) > 0).sum())
    expected = paired_bootstrap(mine, curve)
    assert (c.lo, c.hi) == (pytest.approx(expected["lo"]), pytest.approx(expected["hi"]))
    assert c.auc == pytest.approx(dyn) and c.curve_auc == pytest.approx(curve.mean() / 100)


def test_analyze_writes_the_depth_table_comparison_and_plot(runs):
    tmp, gt, results = runs
    parser = argparse.ArgumentParser()
    analyze.add_parser(parser.add_subparsers())
    out = tmp / "analysis"
    argv = ["analyze", str(results), "--dataset", "uav123", "--root", str(tmp / "bench"), "--out", str(out)]
    args = parser.parse_args(argv)
    assert args.func(args) == 0
    text = (out / "table.md").read_text()
    assert "## UAV123: accuracy against depth and speed (BDTrack exit policies)" in text
    s = stage_macs(tiny_model_config(depth=12, n_enf=7))
    mean_blocks = np.mean([v for e in DYNAMIC_EXITS.values() for v in e])
    gates = np.mean([min(v + 1, 12) - 7 for e in DYNAMIC_EXITS.values() for v in e])
    gmacs = (s.embed + mean_blocks * s.block + s.head + gates * s.gate) / 1e9
    dyn = 100 * _auc(gt["s1"], 3)
    assert f"| deem | dynamic | {dyn:.1f} |" in text and f"| {mean_blocks:.2f} | 1.00 | {gmacs:.3f} |" in text
    assert "- deem (dynamic) against the fixed-depth curve (k = 7, 9, 12) at each sequence's mean depth" in text
    assert "1 sequence(s) outside the curve's depths left out (s4)" in text
    assert (out / "uav123_depth_speed.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
