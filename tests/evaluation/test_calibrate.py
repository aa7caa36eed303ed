"""Threshold calibration: the recorded depths agree with the tracker, the criteria pick what they say, and
the written weights carry the threshold."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from tests.conftest import tiny_model_config
from tests.evaluation.eval_layouts import moving_square_benchmark

from bdtrack.config import TrackConfig
from bdtrack.data.benchmarks import BENCHMARKS
from bdtrack.evaluation.calibrate import (
    EveryDepthEngine,
    calibrate,
    candidate_thresholds,
    evaluate_threshold,
    record_sequence,
    save_calibrated,
)
from bdtrack.evaluation.metrics import get_convention, score_sequence, summarize
from bdtrack.evaluation.speed import MovingTargetClip, spread_exit_gates
from bdtrack.models import build_model
from bdtrack.models.checkpoint import load_model, read_checkpoint
from bdtrack.tracking import Tracker


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("bench")
    moving_square_benchmark(root, n=12)
    sequences = BENCHMARKS["uav123"].load(root, "UAV123")
    torch.manual_seed(0)
    net = build_model(tiny_model_config()).eval()
    spread_exit_gates(net, MovingTargetClip(12, (120, 160), (40, 40), seed=1))
    return net, sequences, root


def _track(net, seq, policy):
    tracker = Tracker.from_net(net, TrackConfig.one_pass(exit_policy=policy), backend="torch")
    tracker.initialize(seq.frame(0), tuple(seq.boxes[0]))
    results = [tracker.track(seq.frame(i)) for i in range(1, len(seq.frames))]
    return np.array([tuple(seq.boxes[0])] + [r.box for r in results]), [r.exit_layer for r in results]


def test_recorded_depths_agree_with_the_tracker(setup):
    net, sequences, _ = setup
    seq = sequences[0]
    engine = EveryDepthEngine(net)
    rec = record_sequence(Tracker(engine, TrackConfig.one_pass(exit_policy="full"), 32, 64), engine, seq)
    assert rec.boxes.shape == (12, 5, 4) and rec.scores.shape == (11, 4)  # depths 2..6, gates 2..5
    full, _ = _track(net, seq, "full")
    np.testing.assert_allclose(rec.boxes[:, -1], full, rtol=0, atol=1e-9)
    # The first tracked frame's crop is the same for every policy: depth k's box is fixed:k's.
    for j, k in enumerate(range(2, 7)):
        fixed, _ = _track(net, seq, f"fixed:{k}")
        np.testing.assert_allclose(rec.boxes[1, j], fixed[1], rtol=0, atol=1e-6)
    _, layers = _track(net, seq, "dynamic")
    hit = np.cumsum(rec.scores[0]) >= net.cfg.exit_threshold
    assert layers[0] == (2 + int(np.argmax(hit)) if hit.any() else 6)


def test_thresholds_and_criteria(setup, tmp_path):
    net, sequences, _ = setup
    conv = get_convention("bdtrack")
    engine = EveryDepthEngine(net)
    tracker = Tracker(engine, TrackConfig.one_pass(exit_policy="full"), 32, 64)
    records = [record_sequence(tracker, engine, s) for s in sequences]
    thresholds = candidate_thresholds(records, 1.0, count=10)
    assert len(thresholds) == 12 and thresholds == sorted(thresholds)
    low, high = (
        evaluate_threshold(records, thresholds[0], 2, 6, 1.0, conv),
        evaluate_threshold(records, thresholds[-1], 2, 6, 1.0, conv),
    )
    assert low.mean_depth == 2.0 and high.mean_depth == 6.0
    full = summarize([score_sequence(_track(net, s, "full")[0], s.boxes, conv, None, s.name) for s in sequences])
    assert high.auc == pytest.approx(full.auc, abs=1e-12)

    by_depth = calibrate(net, sequences, target_depth=4.0, count=10)
    assert by_depth.chosen.mean_depth <= 4.0
    assert len({c.mean_depth for c in by_depth.candidates}) >= 5  # the gates spread the exits
    assert all(c.auc <= by_depth.chosen.auc for c in by_depth.candidates if c.mean_depth <= 4.0)
    assert by_depth.full.mean_depth == 6.0 and by_depth.frames == 22 and by_depth.sequences == 2
    by_drop = calibrate(net, sequences, max_drop=0.0, count=10)
    assert by_drop.chosen.auc >= by_drop.full.auc
    assert all(c.mean_depth >= by_drop.chosen.mean_depth for c in by_drop.candidates if c.auc >= by_drop.full.auc)
    with pytest.raises(ValueError, match=r"target mean depth 1\.0 lies outside \[n_enf=2, depth=6\]"):
        calibrate(net, sequences, target_depth=1.0)

    # Written and read back at a threshold of intermediate depth.
    mid = dataclasses.replace(by_depth, chosen=by_depth.candidates[len(by_depth.candidates) // 2])
    assert 2.5 < mid.chosen.mean_depth < 5.5, mid.chosen
    out = save_calibrated(net, mid, tmp_path / "cal.safetensors", "random.safetensors", {"trained": "x"})
    loaded = load_model(out)
    assert loaded.cfg.exit_threshold == pytest.approx(mid.chosen.threshold, abs=1e-12)
    torch.testing.assert_close(loaded.state_dict(), net.state_dict(), rtol=0, atol=0)
    _, _, meta = read_checkpoint(out)
    record = json.loads(meta["calibration"])
    assert record["threshold"] == mid.chosen.threshold and meta["trained"] == "x"
    # Closed loop, the first tracked frame exits where the recorded scores say (its crop is the same).
    first = [_track(loaded, s, "dynamic")[1][0] for s in sequences]
    expect = []
    for r in records:
        q = np.cumsum(r.scores[0])
        hit = q >= mid.chosen.threshold
        expect.append(2 + int(np.argmax(hit)) if hit.any() else 6)
    assert first == expect


def test_calibrate_command(setup, tmp_path, capsys):
    from bdtrack.cli.main import main
    from bdtrack.models.checkpoint import save_model

    net, _, root = setup
    weights = save_model(net, tmp_path / "w.safetensors", extra_metadata={"trained": "by a test"})
    out = tmp_path / "cal.safetensors"
    args = ["calibrate", str(weights), "--dataset", "uav123", "--root", str(root), "--out", str(out)]
    assert main([*args, "--target-depth", "4", "--threads", "1"]) == 0
    text = capsys.readouterr().out
    assert "2 sequences, 22 tracked frames of uav123 (open loop)" in text and "| full depth |" in text
    assert "exit safe: IoU >= IoU at full depth - 0.05" in text and "| all gates pooled |" in text
    assert all(f"\n| {b} | 22 | " in text for b in range(2, 6))  # the gates in front of blocks 2 … 5
    _, _, meta = read_checkpoint(out)
    record = json.loads(meta["calibration"])
    assert record["mean_depth"] <= 4.0 and meta["trained"] == "by a test" and record["gate_roc_delta"] == 0.05
    assert load_model(out).cfg.exit_threshold == pytest.approx(record["threshold"], abs=1e-12)
    assert main([*args, "--target-depth", "1.5"]) == 1
    assert "target mean depth 1.5 lies outside" in capsys.readouterr().err


def test_roc_auc_by_hand():
    from bdtrack.evaluation.calibrate import roc_auc

    assert roc_auc(np.array([0.1, 0.4, 0.35, 0.8]), np.array([0, 0, 1, 1], bool)) == 0.75
    assert roc_auc(np.array([0.5, 0.5, 0.9]), np.array([1, 0, 0], bool)) == 0.25  # a tie counts one half
    assert np.isnan(roc_auc(np.array([0.2, 0.3]), np.array([1, 1], bool)))


def test_gate_roc_against_the_oracle_label_by_hand():
    from bdtrack.evaluation.calibrate import GateROC, gate_roc

    # IoU at depths 7, 8 and 9 (full); δ = 0.05: exit safe where IoU_k >= IoU_9 - 0.05.
    ious = np.array(
        [[0.8, 0.8, 0.8], [0.5, 0.7, 0.9], [0.9, 0.6, 0.6], [0.2, 0.86, 0.9], [np.nan, 0.5, 0.5]], np.float64
    )
    scores = np.array([[0.9, 0.5], [0.2, 0.7], [0.6, 0.4], [0.3, 0.6], [0.1, 0.1]])
    gates, pooled = gate_roc(scores, ious, n_enf=7, delta=0.05)
    # Gate before block 7: safe on frames 0 and 2, which it scores above 1 and 3. Before block 8: safe on
    # 0, 2 and 3, all scored below the unsafe frame 1. Pooled: 11 of the 5 × 3 pairs ordered right.
    assert gates == [GateROC(7, 4, 2, 1.0), GateROC(8, 4, 3, 0.0)]
    assert pooled == pytest.approx(11 / 15)
    with pytest.raises(ValueError, match=r"need IoUs of shape \(N, G \+ 1\)"):
        gate_roc(scores, ious[:, :2], 7, 0.05)


def test_record_ious_leave_out_invalid_and_absent_frames():
    from bdtrack.evaluation.calibrate import SequenceRecord, record_ious

    gt = np.array([[0, 0, 10, 10], [0, 0, 10, 10], [0, 0, 10, 10], [0, 0, 0, 0]], np.float64)
    boxes = np.zeros((4, 2, 4))
    boxes[:, 0] = [0, 0, 10, 10]
    boxes[:, 1] = [5, 0, 10, 10]  # half inside: IoU 50 / 150
    absent = np.array([False, False, True, False])
    got = record_ious(SequenceRecord("s", gt, absent, boxes, np.zeros((3, 1), np.float32)))
    np.testing.assert_allclose(got[0], [1.0, 1 / 3], rtol=0, atol=1e-12)
    assert np.isnan(got[1:]).all()  # frame 2 flagged absent, frame 3 without a valid box


def test_state_records_are_the_one_pass_trackers_scores_and_overlaps(setup):
    from bdtrack.evaluation.calibration import record_states
    from bdtrack.evaluation.metrics import iou

    net, sequences, _ = setup
    config = TrackConfig(exit_policy="full")  # re-detection on: record_states turns it off
    scores, ious = record_states(net, sequences, config)
    seq = sequences[0]
    tracker = Tracker.from_net(net, dataclasses.replace(config, redetect=False), backend="torch")
    tracker.initialize(seq.frame(0), tuple(seq.boxes[0]))
    results = [tracker.track(seq.frame(i)) for i in range(1, len(seq.frames))]
    np.testing.assert_allclose(scores[0], [1.0] + [r.score for r in results], rtol=0, atol=1e-7)
    boxes = np.array([tuple(seq.boxes[0])] + [r.box for r in results])
    # The overlap written out by hand for one frame, the rest with the scorer's IoU.
    (x, y, w, h), (gx, gy, gw, gh) = boxes[5], seq.boxes[5]
    inter = max(0.0, min(x + w, gx + gw) - max(x, gx)) * max(0.0, min(y + h, gy + gh) - max(y, gy))
    assert ious[0][5] == pytest.approx(inter / (w * h + gw * gh - inter), abs=1e-9)
    np.testing.assert_allclose(ious[0], iou(boxes, seq.boxes), rtol=0, atol=1e-12)
    assert len(scores) == len(ious) == len(sequences) and ious[0][0] == pytest.approx(1.0)


def test_calibrate_states_command_stores_the_thresholds_trackers_start_from(setup, tmp_path, capsys):
    from bdtrack.cli.main import main
    from bdtrack.evaluation.calibration import calibrate_states, record_states
    from bdtrack.models.checkpoint import save_model

    net, sequences, root = setup
    weights = save_model(net, tmp_path / "w.safetensors", extra_metadata={"trained": "by a test"})
    out = tmp_path / "states.safetensors"
    args = ["calibrate", str(weights), "--dataset", "uav123", "--root", str(root), "--threads", "1"]
    assert main([*args, "--states", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "target state on 2 sequences, 22 tracked frames" in text and "| current | 0.4 | 8 | 0.6 |" in text
    expect = calibrate_states(*record_states(net, sequences, TrackConfig()))
    stored = load_model(out).track_defaults
    assert stored == {
        "lost_threshold": expect.lost_threshold,
        "state_window": expect.state_window,
        "uncertain_threshold": expect.uncertain_threshold,
    }
    _, _, meta = read_checkpoint(out)
    record = json.loads(meta["state_calibration"])
    assert record["data"] == "uav123:UAV123" and record["frames"] == 22 and meta["trained"] == "by a test"
    assert record["previous"] == {"lost_threshold": 0.4, "state_window": 8, "uncertain_threshold": 0.6}
    tracker = Tracker.from_weights(out, backend="torch", overrides=["state_window=2"])
    assert (tracker.config.lost_threshold, tracker.config.state_window) == (expect.lost_threshold, 2)
    # Both calibrations in one run: the exit threshold in the model config, the states beside it.
    both = tmp_path / "both.safetensors"
    assert main([*args, "--states", "--target-depth", "4", "--out", str(both)]) == 0
    loaded = load_model(both)
    assert loaded.track_defaults == stored and "calibration" in read_checkpoint(both)[2]
    assert main([*args, "--out", str(tmp_path / "none.safetensors")]) == 2
    assert "say what to calibrate" in capsys.readouterr().err


def test_stored_thresholds_change_what_the_tracker_reports(setup, tmp_path):
    from bdtrack.models.checkpoint import save_model

    net, sequences, _ = setup
    seq = sequences[0]
    states = {}
    for name, stored in (("never", {"lost_threshold": 0.0}), ("always", {"lost_threshold": 1.0})):
        net.track_defaults = {**stored, "uncertain_threshold": 1.0, "state_window": 1, "redetect": False}
        try:
            tracker = Tracker.from_weights(save_model(net, tmp_path / f"{name}.safetensors"), backend="torch")
        finally:
            net.track_defaults = {}
        tracker.initialize(seq.frame(0), tuple(seq.boxes[0]))
        states[name] = {tracker.track(seq.frame(i)).state for i in range(1, len(seq.frames))}
    assert states == {"never": {"uncertain"}, "always": {"lost"}}


def test_calibrate_writes_a_float16_file_back_as_float16(setup, tmp_path):
    from bdtrack.cli.main import main
    from bdtrack.models.checkpoint import save_model

    net, _, root = setup
    args = ["calibrate", "--dataset", "uav123", "--root", str(root), "--threads", "1", "--states"]
    for half in (True, False):
        weights = save_model(net, tmp_path / f"w{half}.safetensors", half=half)
        out = tmp_path / f"out{half}.safetensors"
        assert main([args[0], str(weights), *args[1:], "--out", str(out)]) == 0
        state, _, _ = read_checkpoint(out)
        assert {v.dtype for v in state.values() if v.is_floating_point()} == {torch.float16 if half else torch.float32}
        torch.testing.assert_close(load_model(out).state_dict(), load_model(weights).state_dict(), rtol=0, atol=0)
