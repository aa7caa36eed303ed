"""OPE metrics: six frames that tell the conventions apart, the perfect tracker, got10k equality."""

from __future__ import annotations

import types

import numpy as np
import pytest

from bdtrack.evaluation.metrics import (
    CONVENTIONS,
    center_error,
    iou,
    score_sequence,
    summarize,
    summarize_attributes,
)

NAN = np.nan
GT = np.array([[10, 10, 20, 20], [12, 12, 20, 20], [NAN] * 4, [0, 5, 20, 20], [30, 30, 0, 0], [14, 14, 20, 20]], float)
PRED = np.array(
    [[11, 11, 20, 20], [12, 12, 20, 20], [50, 50, 20, 20], [0, 5, 20, 20], [30, 30, 10, 10], [14, 14, 0, 0]], float
)

# (AUC, S(0.5), P(20)) by convention: the pysot and got10k rows from running those toolkits' own functions, the
# others worked out from their code as read; bdtrack = OSTrack/AVTrack with non-'uav' keys.
TABLE = {
    "pytracking_uav": (0.3254, 0.3333, 1.0000),
    "bdtrack": (0.4841, 0.5000, 0.6667),
    "ostrack_uav": (0.4841, 0.5000, 1.0000),
    "pysot": (0.4524, 0.5000, 1.0000),
    "got10k": (0.5714, 0.6000, 1.0000),
}


@pytest.mark.parametrize("name", sorted(TABLE))
def test_six_frame_vectors_give_the_table(name):
    s = score_sequence(PRED, GT, name)
    auc, s50, p20 = TABLE[name]
    assert s.auc == pytest.approx(auc, abs=5e-5)
    assert s.success[10] == pytest.approx(s50, abs=5e-5)
    assert s.precision_at_20 == pytest.approx(p20, abs=5e-5)


def test_every_convention_is_in_the_table():
    assert set(CONVENTIONS) == set(TABLE)


@pytest.mark.parametrize("name", sorted(CONVENTIONS))
def test_perfect_tracker_scores_20_of_21(name):
    rng = np.random.default_rng(1)
    gt = np.column_stack([rng.uniform(5, 50, (40, 2)), rng.uniform(5, 40, (40, 2))])
    s = summarize([score_sequence(gt, gt, name, name="a"), score_sequence(gt[:7], gt[:7], name, name="b")], name)
    assert s.auc == pytest.approx(20 / 21, abs=1e-12)
    assert s.precision_20 == 1.0 and s.op50 == 1.0 and s.norm_precision == 1.0
    assert s.success[-1] == 0.0  # IoU > 1.0 never holds


def test_two_frame_pair_gives_got10k_reference():
    gt = np.array([[0, 0, 10, 10], [0, 0, 10, 10]], float)
    pred = np.array([[0, 0, 10, 10], [5, 0, 10, 10]], float)  # IoU 1 and 50/150 = 1/3
    assert iou(pred, gt)[1] == pytest.approx(1 / 3)
    pred[1] = [0, 0, 10, 10 / 7]  # IoU 1/7
    assert score_sequence(pred, gt, "got10k").auc == pytest.approx(0.5476, abs=5e-5)


def test_first_frame_is_gt_except_pysot():
    gt = np.array([[10, 10, 20, 20], [10, 10, 20, 20]], float)
    pred = np.array([[100, 100, 20, 20], [10, 10, 20, 20]], float)
    assert score_sequence(pred, gt, "bdtrack").success[0] == 1.0
    assert score_sequence(pred, gt, "pysot").success[0] == 0.5


def test_zero_size_prediction_takes_previous_box_in_pytracking_line():
    gt = np.array([[10, 10, 20, 20]] * 3, float)
    pred = np.array([[10, 10, 20, 20], [10, 10, 20, 20], [0, 0, 0, 0]], float)
    s = score_sequence(pred, gt, "bdtrack")
    assert s.repaired == 1 and s.iou[2] == 1.0
    assert score_sequence(pred, gt, "got10k").iou[2] == 0.0  # used as-is


def test_length_mismatch_pads_or_errors():
    gt = np.array([[10, 10, 20, 20]] * 4, float)
    s = score_sequence(gt[:2], gt, "bdtrack", name="short")
    assert s.length_fixed == 2 and s.success[0] == 0.5  # padded zero boxes are misses
    with pytest.raises(ValueError, match="'short' has 2 boxes but the ground truth has 4"):
        score_sequence(gt[:2], gt, "got10k", name="short")


def test_absent_flags_are_invalid_frames():
    gt = np.array([[10, 10, 20, 20]] * 4, float)
    absent = np.array([False, False, True, True])
    s = score_sequence(gt, gt, "bdtrack", absent=absent)
    assert s.success[0] == 0.5 and s.precision_at_20 == 0.5 and s.invalid_frames == 2
    assert score_sequence(gt, gt, "got10k", absent=absent).success[0] == 1.0  # dropped


def test_normalized_precision_at_020():
    gt = np.array([[0, 0, 10, 10]] * 2, float)
    pred = np.array([[0, 0, 10, 10], [1.5, 0, 10, 10]], float)  # normalised error 0.15
    s = score_sequence(pred, gt, "bdtrack")
    assert s.norm_precision[15] == 1.0 and s.norm_precision[14] == 0.5


def test_sequences_have_equal_weight_and_attributes_average_their_subset():
    gt = np.array([[10, 10, 20, 20]] * 10, float)
    good = score_sequence(gt, gt, name="good")
    bad_pred = gt.copy()
    bad_pred[1:] += 100
    bad = score_sequence(bad_pred, gt, name="bad")  # 1 frame of 10 correct
    s = summarize([good, bad])
    assert s.success[0] == pytest.approx((1.0 + 0.1) / 2)
    att = summarize_attributes([good, bad], {"good": {"FM": True, "CM": False}, "bad": {"FM": True, "CM": True}})
    assert att["FM"].sequences == 2 and att["CM"].sequences == 1
    assert att["CM"].success[0] == pytest.approx(0.1)


def _random_pair(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    gt = np.column_stack([rng.uniform(0, 300, (n, 2)), rng.uniform(5, 80, (n, 2))])
    pred = gt + rng.normal(0, 12, (n, 4))
    pred[:, 2:] = np.abs(pred[:, 2:]) + 1
    return pred, gt


def test_matches_got10k_package_on_random_sequences():
    metrics = pytest.importorskip("got10k.utils.metrics")
    experiments = pytest.importorskip("got10k.experiments")
    calc = types.SimpleNamespace(nbins_iou=21, nbins_ce=51)
    rng = np.random.default_rng(7)
    ours, theirs = [], []
    for k in range(6):
        pred, gt = _random_pair(rng, 60 + 13 * k)
        if k % 2:
            gt[rng.choice(len(gt) - 1, 5, replace=False) + 1] = np.nan  # UAV123-style absent rows
        valid = ~np.isnan(gt).any(1)
        # Per-frame values are convention-free on valid frames.
        np.testing.assert_allclose(
            iou(pred[valid], gt[valid]), metrics.rect_iou(pred[valid].copy(), gt[valid].copy()), rtol=1e-12, atol=1e-12
        )
        np.testing.assert_allclose(center_error(pred[valid], gt[valid]), metrics.center_error(pred[valid], gt[valid]))
        # Curves: got10k's ExperimentUAV123 path (frame 1 = GT, NaN rows dropped) with _calc_curves.
        boxes = pred.copy()
        boxes[0] = gt[0]
        ious, ces = experiments.ExperimentUAV123._calc_metrics(None, boxes, gt)
        succ, prec = experiments.ExperimentOTB._calc_curves(calc, ious, ces)
        mine = score_sequence(pred, gt, "got10k", name=f"s{k}")
        np.testing.assert_array_equal(mine.success, succ)
        np.testing.assert_array_equal(mine.precision, prec)
        ours.append(mine)
        theirs.append((succ, prec))
    overall = summarize(ours, "got10k")
    assert overall.auc == pytest.approx(np.mean(np.mean([t[0] for t in theirs], axis=0)), abs=1e-15)
    assert overall.precision_20 == pytest.approx(np.mean([t[1] for t in theirs], axis=0)[20], abs=1e-15)


def test_bdtrack_convention_equals_got10k_on_clean_sequences():
    """Without invalid GT and degenerate boxes the conventions coincide (first frame aside for pysot)."""
    rng = np.random.default_rng(3)
    pred, gt = _random_pair(rng, 80)
    curves = {c: score_sequence(pred, gt, c) for c in ("bdtrack", "pytracking_uav", "ostrack_uav", "got10k")}
    for c, s in curves.items():
        np.testing.assert_array_equal(s.success, curves["got10k"].success, err_msg=c)
        np.testing.assert_array_equal(s.precision, curves["got10k"].precision, err_msg=c)
