"""OpenCV peers behind the Tracker interface: they follow a moving square, and fall back on failure."""

from __future__ import annotations

import numpy as np
import pytest
from tests.evaluation.eval_layouts import moving_square_frames

from bdtrack.evaluation.metrics import iou
from bdtrack.evaluation.peers import PEER_NAMES, OpenCVTracker
from bdtrack.tracking import TrackResult
from bdtrack.tracking.frames import InvalidBoxError


def test_all_seven_peers_are_available():
    assert set(PEER_NAMES) == {"kcf", "csrt", "mil", "mosse", "medianflow", "tld", "boosting"}


@pytest.mark.parametrize("name", PEER_NAMES)
def test_peer_follows_a_moving_square(name):
    frames, gt = moving_square_frames(10, target=40, seed=1)
    tracker = OpenCVTracker(name)
    tracker.initialize(frames[0], gt[0])
    results = [tracker.track(f) for f in frames[1:]]
    assert all(isinstance(r, TrackResult) and r.exit_layer == 0 and r.score == 1.0 for r in results)
    assert all(r.state == "tracked" for r in results)
    overlaps = iou(np.array([r.box for r in results]), gt[1:])
    assert overlaps.min() > 0.5, (name, overlaps)
    assert tracker.fallbacks == 0


def test_failure_keeps_the_last_good_box_and_is_counted():
    frames, gt = moving_square_frames(4, target=40, seed=2)
    tracker = OpenCVTracker("kcf")
    tracker.initialize(frames[0], gt[0])
    last = None
    for f in frames[1:]:
        last = tracker.track(f)
    blank = np.zeros_like(frames[0])
    failed = [tracker.track(blank) for _ in range(3)]
    assert tracker.fallbacks == 3
    assert all(r.score == 0.0 and r.box == last.box and r.state == "lost" for r in failed)
    tracker.initialize(frames[0], gt[0])  # a new track resets the count
    assert tracker.fallbacks == 0


def test_new_api_gets_an_integer_rectangle_covering_the_float_box():
    frames, _ = moving_square_frames(2, target=40, seed=3)
    tracker = OpenCVTracker("csrt")
    tracker.initialize(frames[0], (10.4, 10.6, 39.8, 40.2))
    assert tracker.box == (10.4, 10.6, 39.8, 40.2)  # the caller's box is what frame 1 reports
    assert all(float(v).is_integer() for v in tracker.track(frames[1]).box)


def test_errors_name_the_problem():
    with pytest.raises(ValueError, match="'goturn' is not one of kcf"):
        OpenCVTracker("goturn")
    tracker = OpenCVTracker("kcf")
    with pytest.raises(RuntimeError, match="before initialize"):
        tracker.track(np.zeros((20, 20, 3), np.uint8))
    with pytest.raises(InvalidBoxError, match="zero width"):
        tracker.initialize(np.zeros((20, 20, 3), np.uint8), (1, 1, 0, 5))
