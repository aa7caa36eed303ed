"""The training-free correlation baseline on a real photo moved by known shifts."""

from __future__ import annotations

import numpy as np
import pytest

from bdtrack.evaluation.runner import TrackerSpec, build_tracker, parse_tracker
from bdtrack.tracking.correlation import CorrelationTracker

skimage_data = pytest.importorskip("skimage.data")
cv2 = pytest.importorskip("cv2")


def _shifted(image: np.ndarray, dx: float, dy: float) -> np.ndarray:
    m = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]])
    return cv2.warpAffine(image, m, (image.shape[1], image.shape[0]), borderMode=cv2.BORDER_REFLECT)


@pytest.mark.parametrize(("stride", "cell"), [(8, 9.5), (16, 19.0)])
def test_follows_a_real_photo_moved_by_known_shifts(stride, cell):
    photo = cv2.cvtColor(skimage_data.astronaut(), cv2.COLOR_RGB2BGR)
    box = np.array([170.0, 70.0, 70.0, 80.0])  # the astronaut's head
    tracker = CorrelationTracker(stride=stride)
    tracker.initialize(photo, box)
    rng = np.random.default_rng(0)
    dx = dy = 0.0
    errors = []
    for _ in range(12):
        dx += float(rng.uniform(-9, 9))
        dy += float(rng.uniform(-9, 9))
        result = tracker.track(_shifted(photo, dx, dy))
        x, y, w, h = result.box
        assert (w, h) == pytest.approx((70.0, 80.0))  # the baseline never changes the box size
        errors.append(np.hypot(x - (box[0] + dx), y - (box[1] + dy)))
        assert 0.0 <= result.score <= 1.0
    # One stride-8 cell of a crop 4·sqrt(wh) = 299 px wide resized to 256 is 9.3 image px (stride 16: 18.7).
    assert max(errors) < cell, errors
    assert float(np.mean(errors)) < cell / 2, errors
    with pytest.raises(ValueError, match="stride=4"):
        CorrelationTracker(stride=4)


def test_a_target_half_out_of_the_frame_keeps_its_size():
    # A 260 px wide window slides over the photo: the head (70 px wide) leaves by the left edge until 56 px of
    # it are out, then comes back. The baseline's box keeps the init size whenever the head is whole again.
    photo = cv2.cvtColor(skimage_data.astronaut(), cv2.COLOR_RGB2BGR)
    head = np.array([170.0, 70.0, 70.0, 80.0])
    offsets = [*range(100, 227, 6), *range(226, 99, -6)]
    tracker = CorrelationTracker()
    tracker.initialize(np.ascontiguousarray(photo[:, 100:360]), head - [100, 0, 0, 0])
    widths = []
    for off in offsets[1:]:
        x, y, w, h = tracker.track(np.ascontiguousarray(photo[:, off : off + 260])).box
        widths.append(w)
    assert min(widths) < 60  # the reported box was clipped while the head was partly out
    truth = head - [offsets[-1], 0, 0, 0]
    assert (w, h) == pytest.approx((70.0, 80.0))  # not shrunk by the edge
    assert np.hypot(x - truth[0], y - truth[1]) < 9.5  # within a cell


def test_a_peer_of_eval():
    assert parse_tracker("correlation") == ("correlation", "")
    spec = TrackerSpec(kind="correlation")
    assert spec.label == "correlation-lite0"
    assert isinstance(build_tracker(spec), CorrelationTracker)


def test_track_before_initialize_is_refused():
    with pytest.raises(RuntimeError, match="before initialize"):
        CorrelationTracker().track(np.zeros((64, 64, 3), np.uint8))


def test_features_of_a_distilled_deit(tmp_path):
    import torch

    from bdtrack.models.deit_features import DeitFeatures

    torch.manual_seed(0)
    path = tmp_path / "student.pth"
    torch.save(DeitFeatures(depth=1).timm_state_dict(), path)
    with pytest.raises(ValueError, match="stride=8"):
        CorrelationTracker(stride=8, deit=str(path))
    with pytest.raises(ValueError, match="deit_tokens='cls'"):
        CorrelationTracker(stride=16, deit=str(path), deit_tokens="cls")
    photo = cv2.cvtColor(skimage_data.astronaut(), cv2.COLOR_RGB2BGR)
    for tokens, channels in (("head", 112), ("raw", 192)):
        tracker = CorrelationTracker(stride=16, deit=str(path), deit_tokens=tokens)
        assert tracker.features_of(np.zeros((256, 256, 3), np.uint8)).shape == (1, channels, 16, 16)
        tracker.initialize(photo, (170.0, 70.0, 70.0, 80.0))
        # The student's features are untrained here: only the fixed box size is asserted.
        assert tracker.track(_shifted(photo, 5, 3)).box[2:] == pytest.approx((70.0, 80.0))
