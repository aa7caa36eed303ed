"""The matching tracker's weights file and its refusals (the head's accuracy is measured in docs/training.md)."""

import numpy as np
import pytest
import torch

from bdtrack.models.matching import MatchingHead
from bdtrack.tracking.matching import MatchingTracker, load_head


def _save(path, head):
    torch.save({"head": head.state_dict(), "parts": head.parts, "width": 16, "scales": head.scales}, path)


def test_a_head_file_round_trips_with_its_grid_and_scales(tmp_path):
    torch.manual_seed(0)
    head = MatchingHead(parts=3, width=16, scales=(0.8, 1.0, 1.25))
    _save(tmp_path / "m.pt", head)
    loaded = load_head(tmp_path / "m.pt")
    assert (loaded.parts, loaded.scales) == (3, (0.8, 1.0, 1.25))
    maps = torch.randn(1, 9 + 3 + 2, 32, 32)
    head.eval()
    for key, value in head(maps).items():
        torch.testing.assert_close(loaded(maps)[key], value)


def test_a_file_without_a_head_is_refused_by_name(tmp_path):
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match=r"other\.pt is not a matching head file"):
        load_head(tmp_path / "other.pt")


def test_bad_settings_and_early_track_are_refused(tmp_path):
    _save(tmp_path / "m.pt", MatchingHead(parts=2, width=16))
    with pytest.raises(ValueError, match=r"window_influence=1.5"):
        MatchingTracker(tmp_path / "m.pt", window_influence=1.5)
    with pytest.raises(ValueError, match=r"size_lr=-0.1"):
        MatchingTracker(tmp_path / "m.pt", size_lr=-0.1)
    tracker = MatchingTracker(tmp_path / "m.pt")
    with pytest.raises(RuntimeError, match=r"before initialize"):
        tracker.track(np.zeros((64, 64, 3), np.uint8))
    # After initialize a frame gets a box inside the frame and a score in [0, 1].
    frame = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    tracker.initialize(frame, (60, 40, 24, 30))
    res = tracker.track(frame)
    x, y, w, h = res.box
    assert 0 <= x and 0 <= y and x + w <= 160 and y + h <= 120 and 0.0 <= res.score <= 1.0
