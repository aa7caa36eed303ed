import numpy as np
import pytest

from bdtrack.config import TrackConfig
from bdtrack.evaluation.calibration import (
    calibrate_states,
    history_mean,
    lost_precision_recall,
    precision_recall,
    truly_below,
)


def test_history_mean_is_the_trackers_running_mean():
    np.testing.assert_allclose(history_mean([0.9, 0.45, 0.2, 0.1, 0.1], 3), [0.9, 0.675, 1.55 / 3, 0.25, 0.4 / 3])
    np.testing.assert_allclose(history_mean([0.3, 0.7], 1), [0.3, 0.7])


def test_truth_counts_missing_targets_as_lost():
    np.testing.assert_array_equal(truly_below([0.5, 0.05, np.nan, 0.1], 0.1), [False, True, True, False])
    assert precision_recall(np.array([True, True, False, False]), np.array([True, False, True, False])) == (0.5, 0.5)
    assert precision_recall(np.zeros(3, bool), np.zeros(3, bool)) == (1.0, 1.0)


def _sequences():
    # On the target (IoU 0.8) the score is 0.7-0.9; on the wrong object (IoU 0) it is 0.25-0.35, and the
    # target is out of view (NaN) at the end with scores near 0.2.
    rng = np.random.default_rng(0)
    scores, ious = [], []
    for _ in range(4):
        s = np.concatenate([rng.uniform(0.7, 0.9, 60), rng.uniform(0.25, 0.35, 30), rng.uniform(0.15, 0.25, 10)])
        i = np.concatenate([np.full(60, 0.8), np.zeros(30), np.full(10, np.nan)])
        scores.append(s)
        ious.append(i)
    return scores, ious


def test_calibration_separates_lost_from_tracked_frames():
    scores, ious = _sequences()
    cal = calibrate_states(scores, ious, windows=(1, 3), thresholds=[0.2, 0.3, 0.4, 0.5, 0.6, 0.7])
    # Any threshold in (0.35, 0.7) splits the frames at window 1; window 3 blurs the change. The first
    # such threshold on the grid wins (ties keep the first).
    assert (cal.lost_threshold, cal.state_window) == (0.4, 1)
    assert (cal.precision, cal.recall) == (1.0, 1.0)
    assert (cal.frames, cal.lost_frames) == (4 * 99, 4 * 40)
    assert cal.uncertain_threshold == 0.4
    assert cal.overrides() == ["lost_threshold=0.4", "state_window=1", "uncertain_threshold=0.4"]
    TrackConfig(**{k.split("=")[0]: float(k.split("=")[1]) for k in cal.overrides() if "window" not in k})
    # The tracker's default thresholds call only the out-of-view frames lost: recall 10 of 40.
    p, r = lost_precision_recall(scores, ious, 0.2, 5)
    assert p == 1.0 and r < 0.25


def test_calibration_refuses_mismatched_inputs():
    with pytest.raises(ValueError, match="3 scores but 2 IoU"):
        calibrate_states([np.zeros(3)], [np.zeros(2)])
    with pytest.raises(ValueError, match="matching score and IoU sequences; got 1 and 0"):
        calibrate_states([np.zeros(3)], [])


def test_a_sequence_a_calibration_cannot_start_is_named():
    from bdtrack.data.sequence import Sequence
    from bdtrack.evaluation.calibration import tracking_start

    boxes = np.array([[1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0, 4.0], [5.0, 2.0, 3.0, 4.0]])
    assert tracking_start(Sequence("ok", ["a.jpg", "b.jpg"], boxes)) == (2, (1.0, 2.0, 3.0, 4.0))
    with pytest.raises(ValueError, match="sequence 'short' has 1 frames"):
        tracking_start(Sequence("short", ["a.jpg"], boxes))
    with pytest.raises(ValueError, match=r"sequence 'empty_box' has 3 frames or a first box \(1.0, 2.0, 0.0, 4.0\)"):
        tracking_start(Sequence("empty_box", ["a.jpg"] * 3, np.array([[1.0, 2.0, 0.0, 4.0]] * 3)))
