"""The static peer: the init box on every frame, through the tracker interface and ``bdtrack eval``."""

from __future__ import annotations

import numpy as np
import pytest
from tests.evaluation.eval_layouts import moving_square_benchmark, moving_square_frames
from tests.evaluation.test_eval_runner import cli, lines

from bdtrack.evaluation.peers import StaticTracker
from bdtrack.evaluation.runner import TrackerSpec, build_tracker, parse_tracker
from bdtrack.tracking.frames import InvalidBoxError, InvalidFrameError


def test_static_keeps_the_init_box_while_the_target_moves():
    frames, gt = moving_square_frames(12, target=40, seed=1)  # 2 px right, 1 px down a frame
    tracker = StaticTracker()
    tracker.initialize(frames[0], gt[0])
    results = [tracker.track(f) for f in frames[1:]]
    assert all(r.box == tuple(gt[0]) and r.score == 1.0 and r.state == "tracked" for r in results)
    # The overlap of a 40-px square with itself moved by (2t, t): (40 − 2t)(40 − t) / (2·40² − that).
    t = np.arange(1, 12)
    inter = (40 - 2 * t) * (40 - t)
    expected = inter / (2 * 1600 - inter)
    boxes = np.array([r.box for r in results])
    x1, y1 = np.maximum(boxes[:, 0], gt[1:, 0]), np.maximum(boxes[:, 1], gt[1:, 1])
    x2 = np.minimum(boxes[:, 0] + boxes[:, 2], gt[1:, 0] + gt[1:, 2])
    y2 = np.minimum(boxes[:, 1] + boxes[:, 3], gt[1:, 1] + gt[1:, 3])
    got = (x2 - x1) * (y2 - y1) / (2 * 1600 - (x2 - x1) * (y2 - y1))
    np.testing.assert_allclose(got, expected)


def test_static_checks_its_input():
    tracker = StaticTracker()
    with pytest.raises(RuntimeError, match="before initialize"):
        tracker.track(np.zeros((20, 20, 3), np.uint8))
    with pytest.raises(InvalidBoxError):
        tracker.initialize(np.zeros((20, 20, 3), np.uint8), (5, 5, 0, 4))
    tracker.initialize(np.zeros((20, 20, 3), np.uint8), (5, 5, 4, 4))
    with pytest.raises(InvalidFrameError, match="frame must be a non-empty uint8 image"):
        tracker.track(np.zeros((20, 20, 3), np.float32))


def test_static_through_eval_and_analyze(tmp_path, capsys):
    assert parse_tracker("static") == ("static", "")
    assert isinstance(build_tracker(TrackerSpec("static")), StaticTracker)
    assert TrackerSpec("static").label == "static"
    root = tmp_path / "bench"
    gt = moving_square_benchmark(root, n=10)
    results = tmp_path / "results"
    argv = ["eval", "--dataset", "uav123", "--root", str(root), "--tracker", "static"]
    assert cli("bdtrack.cli.eval", [*argv, "--out", str(results / "static" / "uav123"), "--no-progress"]) == 0
    for name, boxes in gt.items():
        first = ",".join(f"{v:g}" for v in boxes[0])
        assert lines(results / "static" / "uav123" / f"{name}.txt") == [first] * 10
    argv = ["analyze", str(results), "--dataset", "uav123", "--root", str(root), "--out", str(tmp_path / "an")]
    assert cli("bdtrack.cli.analyze", [*argv, "--no-plots"]) == 0
    assert "| static |" in capsys.readouterr().out
