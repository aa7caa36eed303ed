import math

import cv2
import numpy as np
import pytest
import torch
from tests.conftest import tiny_model_config

from bdtrack.config import ConfigError, TrackConfig
from bdtrack.models import build_model
from bdtrack.tracking import InvalidBoxError, InvalidFrameError, Tracker


@pytest.fixture
def tracker():
    return Tracker.from_net(build_model(tiny_model_config()), TrackConfig(), backend="torch")


def _frame(h=120, w=160, seed=0):
    return np.random.default_rng(seed).integers(0, 255, (h, w, 3), dtype=np.uint8)


def _net_that_answers(offset, size, score_logit=2.0):
    """A real network whose head gives the same maps for every crop (silent towers: each map is its closing
    bias) and whose first exit gate always fires: the tracker's geometry alone decides where the box goes."""
    net = build_model(tiny_model_config(search_size=80))  # a 5×5 score map: the Hann window peaks at (2, 2)
    with torch.no_grad():
        for p in net.box_head.parameters():
            p.zero_()
        net.box_head.conv5_ctr.bias.fill_(score_logit)
        net.box_head.conv5_size.bias.copy_(torch.logit(torch.tensor(size)))
        net.box_head.conv5_offset.bias.copy_(torch.tensor(offset))
        for block, gate in net.exit_gates.items():
            gate.fc.weight.zero_()
            gate.fc.bias.fill_(10.0 if int(block) == net.cfg.n_enf else -10.0)
    return net


def test_the_box_lands_where_the_network_points():
    """Hand-computed: OSTrack crops (side ceil(4·sqrt(wh)), rounded origin), the Hann peak, map-back."""
    net = _net_that_answers(offset=(1.0, 0.0), size=(0.25, 0.2))
    tracker = Tracker.from_net(net, TrackConfig.one_pass(), backend="torch")
    f = _frame()
    tracker.initialize(f, (40, 30, 20, 16))
    res = tracker.track(f)
    # Search crop: side ceil(4·sqrt(320)) = 72 around (50, 38): origin (14, 2). Cell (2, 2) + offset (1, 0)
    # of 5: (0.6, 0.4) of the crop → centre (14 + 43.2, 2 + 28.8); size (0.25, 0.2)·72 = (18, 14.4).
    assert res.box == pytest.approx((48.2, 23.6, 18.0, 14.4), abs=1e-4)
    assert res.score == pytest.approx(1 / (1 + math.exp(-2.0)), abs=1e-6)  # sigmoid of the score bias
    assert (res.exit_layer, res.state, res.head_calls) == (2, "tracked", 1)  # n_enf blocks, then the gate
    # The next frame through the OpenCV spelling: side ceil(4·sqrt(18·14.4)) = 65 around (57.2, 30.8),
    # origin (round(24.7), round(-1.7)) = (25, -2) → centre (25 + 39, -2 + 26), size (16.25, 13).
    ok, box = tracker.update(f)
    assert ok and box == pytest.approx((55.875, 17.5, 16.25, 13.0), abs=1e-4)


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
    tracker.initialize(np.repeat(gray[:, :, None], 3, axis=2), (40, 30, 20, 16))
    three = [tracker.track(np.repeat(gray[:, :, None], 3, axis=2)) for _ in range(2)]
    tracker.initialize(gray, (40, 30, 20, 16))
    one = [tracker.track(gray[:, :, None]), tracker.track(gray)]
    assert [r.box for r in one] == [r.box for r in three]  # gray is the same grey level in all three channels
    assert [r.score for r in one] == [r.score for r in three]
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


def test_aspect_lr_zero_keeps_the_init_aspect_and_moves_the_scale():
    """The head asks for a 1.25 aspect; with aspect_lr 0 the box keeps the init box's 2:1 and only its scale
    sqrt(w·h) moves, at size_lr · score (no penalty: k 0, no window). By hand: search side ceil(4·sqrt(200))
    = 57, head size (0.25, 0.2)·57 = (14.25, 11.4), score sigmoid(2)."""
    net = _net_that_answers(offset=(0.5, 0.5), size=(0.25, 0.2))
    lr = 1 / (1 + math.exp(-2.0))
    want_scale = math.sqrt(200.0) * (1 - lr) + math.sqrt(14.25 * 11.4) * lr
    common = dict(penalty_k=0.0, window_influence=0.0, size_lr=1.0, redetect=False)
    kept = Tracker.from_net(net, TrackConfig(aspect_lr=0.0, **common), backend="torch")
    kept.initialize(_frame(), (40, 30, 20, 10))
    _, _, w, h = kept.track(_frame()).box
    assert w / h == pytest.approx(2.0, rel=1e-9)
    assert math.sqrt(w * h) == pytest.approx(want_scale, rel=1e-6)
    free = Tracker.from_net(net, TrackConfig(**common), backend="torch")  # aspect_lr None: w and h at one rate
    free.initialize(_frame(), (40, 30, 20, 10))
    _, _, w, h = free.track(_frame()).box
    assert (w, h) == pytest.approx((20 * (1 - lr) + 14.25 * lr, 10 * (1 - lr) + 11.4 * lr), rel=1e-6)
    with pytest.raises(ConfigError, match=r"track\.aspect_lr=1\.5"):
        TrackConfig(aspect_lr=1.5)
