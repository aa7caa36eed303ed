"""The online correlation filter on a real photo moved and zoomed by known amounts."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from bdtrack.evaluation.runner import TrackerSpec, build_tracker, parse_tracker
from bdtrack.tracking.dcf import DCFTracker, auto_runtime, gaussian_label, shift_spectrum, subcell_peak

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
