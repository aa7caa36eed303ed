import math

import cv2
import numpy as np
import pytest
from tests.conftest import tiny_model_config

from bdtrack.config import TrackConfig
from bdtrack.models import build_model
from bdtrack.tracking import InvalidBoxError, InvalidFrameError, Tracker, TrackResult


@pytest.fixture
def tracker():
    return Tracker.from_net(build_model(tiny_model_config()), TrackConfig(), backend="torch")


def _frame(h=120, w=160, seed=0):
    return np.random.default_rng(seed).integers(0, 255, (h, w, 3), dtype=np.uint8)


def test_track_result_and_opencv_api(tracker):
    f = _frame()
    tracker.initialize(f, (40, 30, 20, 16))
    res = tracker.track(f)
    assert isinstance(res, TrackResult) and len(res.box) == 4
    assert 0 <= res.score <= 1 and res.exit_layer in range(2, 7)
    tracker.init(f, (40, 30, 20, 16))
    ok, box = tracker.update(f)
    assert isinstance(ok, bool) and len(box) == 4


def test_bgr_and_rgb_inputs_agree(tiny_cfg):
    net = build_model(tiny_cfg)
    bgr = Tracker.from_net(net, TrackConfig(color="bgr"), backend="torch")
    rgb = Tracker.from_net(net, TrackConfig(color="rgb"), backend="torch")
    f = _frame()
    bgr.initialize(f, (40, 30, 20, 16))
    rgb.initialize(f[:, :, ::-1].copy(), (40, 30, 20, 16))
    for i in range(3):
        g = _frame(seed=i + 1)
        a, b = bgr.track(g), rgb.track(g[:, :, ::-1].copy())
        assert a.box == b.box and a.exit_layer == b.exit_layer


def test_gray_rgba_and_single_channel_frames(tracker):
    f = _frame()
    gray = cv2.cvtColor(f, cv2.COLOR_BGR2GRAY)
    tracker.initialize(gray, (40, 30, 20, 16))
    assert len(tracker.track(gray[:, :, None]).box) == 4
    bgra = cv2.cvtColor(f, cv2.COLOR_BGR2BGRA)
    tracker.initialize(bgra, (40, 30, 20, 16))
    r1 = tracker.track(bgra)
    tracker.initialize(f, (40, 30, 20, 16))
    r2 = tracker.track(f)
    assert r1.box == r2.box  # alpha is dropped


def test_frames_smaller_than_the_crop(tracker):
    f = _frame(12, 9)
    tracker.initialize(f, (2, 3, 4, 5))
    for _ in range(3):
        x, y, w, h = tracker.track(f).box
        assert 0 <= x and 0 <= y and x + w <= 9 + 1e-9 and y + h <= 12 + 1e-9


def test_target_leaving_the_frame_never_gives_nan(tracker):
    tracker.initialize(_frame(), (140, 100, 20, 20))  # touches the bottom-right corner
    for i in range(10):
        # Frames of changing size and pure black ones: the box must stay finite and inside.
        f = _frame(100 + 5 * i, 150, seed=i) if i % 3 else np.zeros((90, 120, 3), np.uint8)
        res = tracker.track(f)
        x, y, w, h = res.box
        assert all(math.isfinite(v) for v in res.box) and math.isfinite(res.score)
        assert x >= 0 and y >= 0 and w > 0 and h > 0 and x + w <= f.shape[1] + 1e-6 and y + h <= f.shape[0] + 1e-6


@pytest.mark.parametrize(
    ("box", "message"),
    [
        ((10, 20, 0, 5), r"init box \(10, 20, 0, 5\) has zero width"),
        ((10, 20, 5, 0), "has zero height"),
        ((10, 20, -5, 5), "has a negative width"),
        ((10, float("nan"), 5, 5), "contains NaN"),
        ((10, 20, 5), "has 3 values"),
        ((500, 20, 5, 5), r"lies outside the 160x120 frame"),
        ((-30, 20, 10, 5), "lies outside"),
        ("abc", "is not 4 numbers"),
    ],
)
def test_bad_init_boxes(tracker, box, message):
    with pytest.raises(InvalidBoxError, match=message):
        tracker.initialize(_frame(), box)


@pytest.mark.parametrize(
    ("frame", "message"),
    [
        (np.zeros((10, 10, 3), np.float32), "dtype float32"),
        (np.zeros((10, 10, 2), np.uint8), r"shape \(10, 10, 2\)"),
        (np.zeros((0, 10, 3), np.uint8), "shape"),
        ([[1, 2]], "not a numpy array"),
    ],
)
def test_bad_frames(tracker, frame, message):
    with pytest.raises(InvalidFrameError, match=message):
        tracker.initialize(frame, (1, 1, 3, 3))


def test_track_before_initialize(tracker):
    with pytest.raises(RuntimeError, match="before initialize"):
        tracker.track(_frame())


def test_a_degenerate_network_output_keeps_the_previous_box(tiny_cfg):
    import torch

    net = build_model(tiny_cfg)
    with torch.no_grad():
        net.box_head.conv5_offset.bias.fill_(float("nan"))
    t = Tracker.from_net(net, backend="torch")
    t.initialize(_frame(), (40, 30, 20, 16))
    assert t.track(_frame()).box == (40.0, 30.0, 20.0, 16.0)


def test_ostrack_map_back_differs_by_the_origin_rounding(tiny_cfg):
    # Box centre 205.3: the search crop (side ceil(sqrt(10·10)·4) = 40) starts at round(185.3) = 185, while
    # OSTrack maps back through 205.3 − 20 = 185.3: the same prediction lands 0.3 px apart.
    net = build_model(tiny_cfg)
    a = Tracker.from_net(net, TrackConfig(map_back="crop", hann_window=False, redetect=False), backend="torch")
    b = Tracker.from_net(net, TrackConfig(map_back="ostrack", hann_window=False, redetect=False), backend="torch")
    f = _frame(400, 400)
    for t in (a, b):
        t.initialize(f, (200.3, 200.0, 10.0, 10.0))
    ra, rb = a.track(f), b.track(f)
    assert rb.box[0] - ra.box[0] == pytest.approx(0.3, abs=1e-9)
    assert rb.box[1] == pytest.approx(ra.box[1], abs=1e-9) and rb.box[2:] == ra.box[2:]


@pytest.mark.parametrize("units", [False, True])
def test_torch_bf16_warns_on_a_cpu_without_bf16_kernels(monkeypatch, caplog, units):
    monkeypatch.setattr("bdtrack.tracking.engine.torch_cpu_bf16", lambda: units)
    with caplog.at_level("WARNING", logger="bdtrack.tracking.engine"):
        Tracker.from_net(build_model(tiny_model_config()), TrackConfig(), precision="bf16", backend="torch")
    warned = [r.getMessage() for r in caplog.records if "no fast bf16 kernels" in r.getMessage()]
    assert len(warned) == (0 if units else 1)
    if warned:
        assert "use precision='fp32' on this CPU" in warned[0]


def test_head_policies_track_with_torch_and_are_refused_by_exported_backends(tiny_cfg, tmp_path):
    from bdtrack.export.manifest import ExportError

    net = build_model(tiny_cfg)
    f = _frame()
    # confidence:1.0 never passes: all 6 blocks, checks at depths 2..5 and the head at 6 (5 head calls),
    # and the same box as full depth.
    full, never = (
        Tracker.from_net(net, TrackConfig(exit_policy="full"), backend="torch"),
        Tracker.from_net(net, TrackConfig(exit_policy="confidence:1.0"), backend="torch"),
    )
    for t in (full, never):
        t.initialize(f, (40, 30, 20, 16))
    a, b = full.track(f), never.track(f)
    assert (a.exit_layer, a.head_calls) == (6, 1) and (b.exit_layer, b.head_calls) == (6, 5)
    assert a.box == b.box
    for backend in ("onnxruntime", "openvino"):
        with pytest.raises(ExportError, match=r"'patience:2' runs the head at every depth"):
            Tracker.from_net(net, TrackConfig(exit_policy="patience:2"), backend=backend, export_dir=tmp_path / "x")
    assert not (tmp_path / "x").exists()  # refused before exporting
