"""The online correlation filter on a real photo moved and zoomed by known amounts."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import torch

from bdtrack.evaluation.runner import TrackerSpec, build_tracker, parse_tracker
from bdtrack.tracking.dcf import (
    DCFTracker,
    auto_runtime,
    dcf_defaults,
    dcf_option_strings,
    dcf_options,
    gaussian_label,
    shift_spectrum,
    subcell_peak,
)

skimage_data = pytest.importorskip("skimage.data")
cv2 = pytest.importorskip("cv2")

HEAD = np.array([170.0, 70.0, 70.0, 80.0])  # the astronaut's head in skimage's astronaut.png


def _warped(image: np.ndarray, dx: float, dy: float, zoom: float = 1.0, centre=(205.0, 110.0)) -> np.ndarray:
    """The image zoomed by ``zoom`` about ``centre``, then moved by (dx, dy)."""
    cx, cy = centre
    m = np.array([[zoom, 0.0, cx - zoom * cx + dx], [0.0, zoom, cy - zoom * cy + dy]])
    return cv2.warpAffine(image, m, (image.shape[1], image.shape[0]), borderMode=cv2.BORDER_REFLECT)


@pytest.fixture(scope="module")
def photo() -> np.ndarray:
    return cv2.cvtColor(skimage_data.astronaut(), cv2.COLOR_RGB2BGR)


def shifted_track(photo: np.ndarray, runtime: str) -> tuple[list[tuple], list[float]]:
    """Boxes of a one-scale filter on the photo moved by 12 random shifts, and their errors in px."""
    tracker = DCFTracker(scales=(1.0,), runtime=runtime, threads=1)
    tracker.initialize(photo, HEAD)
    rng = np.random.default_rng(0)
    dx = dy = 0.0
    boxes, errors = [], []
    for _ in range(12):
        dx += float(rng.uniform(-9, 9))
        dy += float(rng.uniform(-9, 9))
        result = tracker.track(_warped(photo, dx, dy))
        x, y, w, h = result.box
        assert (w, h) == pytest.approx((70.0, 80.0))  # one scale: the size is held
        assert 0.0 <= result.score <= 1.0
        boxes.append(result.box)
        errors.append(math.hypot(x - (HEAD[0] + dx), y - (HEAD[1] + dy)))
    return boxes, errors


def test_follows_a_real_photo_moved_by_known_shifts(photo):
    _, errors = shifted_track(photo, "torch")
    # One stride-8 cell of the 4·sqrt(wh) = 299 px crop resized to 256 is 9.3 image px; the parabola refines it.
    assert max(errors) < 4.0, errors
    assert float(np.mean(errors)) < 2.0, errors


def test_the_size_follows_a_zoom(photo):
    tracker = DCFTracker(threads=1)
    tracker.initialize(photo, HEAD)
    zoom = 1.0
    for _ in range(10):
        zoom *= 1.03
        result = tracker.track(_warped(photo, 0.0, 0.0, zoom))
    # The head is 1.03^10 = 1.34 times larger; the filter's three scales move the size half-way each frame.
    area = result.box[2] * result.box[3] / (HEAD[2] * HEAD[3])
    assert 1.2 < math.sqrt(area) < 1.45, result.box
    shrink = DCFTracker(threads=1)
    shrink.initialize(photo, HEAD)
    zoom = 1.0
    for _ in range(10):
        zoom /= 1.03
        result = shrink.track(_warped(photo, 0.0, 0.0, zoom))
    area = result.box[2] * result.box[3] / (HEAD[2] * HEAD[3])
    assert 0.65 < math.sqrt(area) < 0.85, result.box


def test_a_target_half_out_of_the_frame_keeps_its_size(photo):
    # A 260 px wide window slides over the photo: the head (70 px wide) leaves by the left edge until 56 px of
    # it are out, then comes back to where it started.
    offsets = [*range(100, 227, 6), *range(226, 99, -6)]
    tracker = DCFTracker(runtime="torch")
    tracker.initialize(np.ascontiguousarray(photo[:, 100:360]), HEAD - [100, 0, 0, 0])
    for off in offsets[1:]:
        frame = np.ascontiguousarray(photo[:, off : off + 260])
        x, y, w, h = tracker.track(frame).box
        assert x >= 0 and x + w <= 260 and w >= 2  # the reported box lies in the frame
    truth = HEAD - [offsets[-1], 0, 0, 0]
    assert w == pytest.approx(70.0, abs=10.0) and h == pytest.approx(80.0, abs=10.0)  # not shrunk by the edge
    assert math.hypot(x - truth[0], y - truth[1]) < 6.0


def test_shift_spectrum_moves_the_content_to_the_centre():
    x = torch.randn(3, 16, 16, dtype=torch.float64)
    for dy, dx in [(2, 3), (-1, 5), (0, -7)]:
        moved = torch.fft.ifft2(shift_spectrum(torch.fft.fft2(x), dy, dx)).real
        assert torch.allclose(moved, torch.roll(x, (-dy, -dx), (1, 2)), atol=1e-9)
    spectrum = torch.fft.fft2(x)
    halves = shift_spectrum(shift_spectrum(spectrum, 0.5, -1.5), 0.5, -1.5)
    assert torch.allclose(halves, shift_spectrum(spectrum, 1.0, -3.0), atol=1e-9)


def test_an_occluded_frame_is_not_learned(photo):
    tracker = DCFTracker(threads=1)
    tracker.initialize(photo, HEAD)
    for _ in range(3):
        tracker.track(photo)
    before = tracker._num.clone()
    covered = photo.copy()
    covered[40:190, 140:270] = (30, 160, 30)  # a green board over the head and around it
    low = tracker.track(covered)
    assert torch.equal(tracker._num, before)  # its peak is far below the running mean: no update
    after = tracker.track(photo)
    assert after.score > low.score
    assert math.hypot(after.box[0] - HEAD[0], after.box[1] - HEAD[1]) < 4.0


def test_subcell_peak_finds_the_vertex_of_a_parabola():
    y = torch.arange(9.0)[:, None]
    x = torch.arange(9.0)[None, :]
    response = 1.0 - 0.1 * (y - 3.3) ** 2 - 0.1 * (x - 5.8) ** 2
    py, px, peak = subcell_peak(response)
    assert (py, px) == pytest.approx((3.3, 5.8), abs=1e-4)
    assert peak == pytest.approx(1.0 - 0.1 * 0.3**2 - 0.1 * 0.2**2)
    # A peak at the edge takes its neighbour across the border: the response is circular.
    wrapped = torch.roll(response, (-3, -5), (0, 1))
    py, px, _ = subcell_peak(wrapped)
    assert (py, px) == pytest.approx((0.3, 0.8), abs=1e-4)


def test_gaussian_label_peaks_at_the_middle_cell():
    label = gaussian_label(32, 1.5)
    assert divmod(int(label.argmax()), 32) == (16, 16)
    assert float(label[16, 16]) == 1.0
    assert float(label[16, 17]) == pytest.approx(math.exp(-1 / (2 * 1.5**2)))


def test_auto_runtime_keeps_openvino_out_when_told(monkeypatch):
    monkeypatch.setenv("BDTRACK_BACKEND", "torch")
    assert auto_runtime(torch.device("cpu")) == "torch"
    assert DCFTracker().runtime == "torch"
    monkeypatch.setenv("BDTRACK_BACKEND", "openvino")
    assert auto_runtime(torch.device("cpu")) == "openvino"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"lam": 0.0}, "lam=0.0"),
        ({"learning_rate": 1.5}, "learning_rate=1.5"),
        ({"sigma_factor": float("nan")}, "sigma_factor=nan"),
        ({"scales": (0.9, 1.1)}, "scales=.*include 1.0"),
        ({"crop_size": 100}, "crop_size=100"),
        ({"border": "wrap"}, "border='wrap'"),
        ({"runtime": "cuda"}, "runtime='cuda'"),
        ({"lost_threshold": 0.7, "uncertain_threshold": 0.6}, "lost_threshold=0.7"),
        ({"state_window": 0}, "state_window=0"),
        ({"redetect_every": 1.5}, "redetect_every=1.5"),
        ({"max_side": 100}, "max_side=100 must be an integer of at least crop_size=256"),
    ],
)
def test_bad_options_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DCFTracker(**kwargs)


def test_track_before_initialize_is_refused(photo):
    with pytest.raises(RuntimeError, match="before initialize"):
        DCFTracker(runtime="torch").track(photo)


def test_a_peer_of_eval(photo):
    assert parse_tracker("dcf") == ("dcf", "")
    spec = TrackerSpec("dcf", "", threads=1)
    assert spec.label == "dcf-lite0"
    tracker = build_tracker(spec)
    assert isinstance(tracker, DCFTracker)
    tracker.initialize(photo, HEAD)
    assert tracker.track(photo).box == pytest.approx(tuple(HEAD), abs=1.0)


def _scene(photo: np.ndarray, at: tuple[int, int] | None) -> np.ndarray:
    """skimage's coffee photo (400 × 600) with the astronaut's head and shoulders (140 × 110 px) pasted at
    ``at`` = (x, y), or nowhere."""
    scene = cv2.cvtColor(skimage_data.coffee(), cv2.COLOR_RGB2BGR)
    if at is not None:
        x, y = at
        scene[y : y + 140, x : x + 110] = photo[50:190, 150:260]
    return scene


@pytest.mark.parametrize("crop_size", [256, 72])  # 32 and 9 cells: an even and an odd map
def test_frame_response_finds_the_target_anywhere_in_the_frame(photo, crop_size):
    tracker = DCFTracker(runtime="torch", crop_size=crop_size)
    tracker.initialize(_scene(photo, (40, 40)), HEAD - [110, 10, 0, 0])  # head at (60, 60)
    rgb = cv2.cvtColor(_scene(photo, (420, 220)), cv2.COLOR_BGR2RGB)  # head at (440, 240), centre (475, 280)
    tracker._box = np.array([440.0, 240.0, 70.0, 80.0])
    (cx, cy), *_ = tracker.frame_candidates(rgb)
    response, px, pad = tracker.frame_response(rgb, (70.0, 80.0))
    assert math.hypot(cx - 475.0, cy - 280.0) < 2 * 8 * px  # within two cells of the head's centre
    # The value at a cell is the response at the centre of a crop centred there, as the tracker computes it:
    # checked at the peak and at cells around it, away from the target too.
    n, c0 = crop_size // 8, crop_size // 16
    i0 = round((cy / px + pad - crop_size / 2) / 8) + c0
    j0 = round((cx / px + pad - crop_size / 2) / 8) + c0
    rows, cols = response.shape
    far = (c0 + (rows - n) // 4, c0 + (cols - n) // 4)  # a valid cell far from the head
    assert far[0] < i0 - 3 and far[1] < j0 - 3
    for i, j in [(i0, j0), (i0 + 1, j0 - 2), (i0 - 3, j0 + 3), far]:
        centre = (((j - c0) * 8 + crop_size / 2 - pad) * px, ((i - c0) * 8 + crop_size / 2 - pad) * px)
        box = np.array([centre[0] - 35.0, centre[1] - 40.0, 70.0, 80.0])
        spectra, _ = tracker._spectra(rgb, box, (1.0,))
        crop = torch.fft.ifft2((tracker._filter() * spectra[0]).sum(0)).real
        assert float(response[i, j]) == pytest.approx(float(crop[n // 2, n // 2]), abs=0.03), (i, j)


def test_a_target_that_leaves_is_lost_and_found_again_elsewhere(photo):
    tracker = DCFTracker(threads=1)
    start = HEAD - [110, 10, 0, 0]  # the head at (60, 60) in the scene
    tracker.initialize(_scene(photo, (40, 40)), start)
    boxes_before = [tracker.track(_scene(photo, (40, 40))).box for _ in range(5)]
    assert tracker.track(_scene(photo, (40, 40))).state == "tracked"
    boxes_before.append(tracker.track(_scene(photo, (40, 40))).box)
    states, boxes = [], []
    for _ in range(15):  # the target is gone
        result = tracker.track(_scene(photo, None))
        states.append(result.state)
        boxes.append(result.box)
    assert states[-1] == "lost" and states.count("lost") >= 8, states
    first = states.index("lost")
    assert all(s == "lost" for s in states[first:]), states
    before = boxes[first - 1] if first else boxes_before[-1]
    assert all(b == before for b in boxes[first:])  # from the frame it is lost on, the box is held
    for _ in range(3):  # back, far from where it left
        result = tracker.track(_scene(photo, (420, 220)))
    assert result.state == "tracked", result
    assert math.hypot(result.box[0] - 440.0, result.box[1] - 240.0) < 4.0, result.box
    assert result.box[2:] == pytest.approx((70.0, 80.0), rel=0.15)


def test_without_redetect_the_filter_is_never_lost(photo):
    tracker = DCFTracker(threads=1, redetect=False)
    tracker.initialize(_scene(photo, (40, 40)), HEAD - [110, 10, 0, 0])
    for _ in range(3):  # the first tracked frames set the mean peak the ratios are taken against
        tracker.track(_scene(photo, (40, 40)))
    states = [tracker.track(_scene(photo, None)).state for _ in range(12)]
    assert "lost" not in states and "uncertain" in states, states


def test_dcf_options_read_each_value_as_its_default_type():
    options = dcf_options(["redetect=off", "lost_threshold=0.3", "state_window=4", "scales=0.9/1/1.1", "border=zero"])
    assert options == {
        "redetect": False,
        "lost_threshold": 0.3,
        "state_window": 4,
        "scales": (0.9, 1.0, 1.1),
        "border": "zero",
    }
    assert DCFTracker(runtime="torch", **options).state_window == 4
    with pytest.raises(ValueError, match=re.escape("cfg.yaml 'redetect=maybe': 'maybe' is not true/false")):
        dcf_options(["redetect=maybe"], "cfg.yaml")
    with pytest.raises(ValueError, match="'threads=2': not KEY=VALUE"):
        dcf_options(["threads=2"])  # the caller's, not an option
    # A run records every option; the strings read back to the same values.
    recorded = dcf_option_strings(options)
    assert "redetect=false" in recorded and "scales=0.9/1.0/1.1" in recorded and "anchor=0.6" in recorded
    assert dcf_options(recorded) == {**dcf_defaults(), **options}


def test_without_learning_the_state_still_follows_the_peak(photo):
    # learning_rate 0 keeps the first frame's filter; the mean peak still comes from the tracked frames.
    tracker = DCFTracker(threads=1, learning_rate=0.0)
    tracker.initialize(_scene(photo, (40, 40)), HEAD - [110, 10, 0, 0])
    for _ in range(3):
        tracker.track(_scene(photo, (40, 40)))
    states = [tracker.track(_scene(photo, None)).state for _ in range(12)]
    assert states[-1] == "lost", states


def test_redetect_every_spaces_the_whole_frame_searches(photo, monkeypatch):
    tracker = DCFTracker(threads=1, redetect_every=3)
    tracker.initialize(_scene(photo, (40, 40)), HEAD - [110, 10, 0, 0])
    for _ in range(3):
        tracker.track(_scene(photo, (40, 40)))
    searches = []
    original = tracker.frame_candidates
    monkeypatch.setattr(tracker, "frame_candidates", lambda image: searches.append(1) or original(image))
    lost = 0
    while lost < 7:
        lost += tracker.track(_scene(photo, None)).state == "lost"
    # The frame the track is lost on runs no search; of the 6 lost frames after it, the 1st and 4th search.
    assert len(searches) == 2, searches
