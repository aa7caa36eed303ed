"""Tiny targets, the penalised box update, the target state and re-detection (issue 13)."""

import math

import cv2
import numpy as np
import pytest
import torch
from tests.conftest import tiny_model_config

from bdtrack.config import ConfigError, TrackConfig, apply_overrides
from bdtrack.data.crops import CropWindow, clip_box
from bdtrack.models import build_model
from bdtrack.tracking import Tracker
from bdtrack.tracking.engine import EngineOutput


def _frame(h=120, w=160, seed=0):
    return np.random.default_rng(seed).integers(0, 255, (h, w, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return build_model(tiny_model_config())


# ---------------------------------------------------------------------- tiny targets
@pytest.mark.parametrize("side", [3, 4, 5, 8])
def test_clip_keeps_tiny_boxes_their_size(side):
    box = np.array([50.0, 40.0, side, side])
    np.testing.assert_allclose(clip_box(box, (120, 160), 2.0), box)
    # OSTrack's margin makes every box at least 10×10.
    np.testing.assert_allclose(clip_box(box, (120, 160), 10.0)[2:], [10.0, 10.0])
    # At the border a tiny box keeps 2 px inside the frame, and its size.
    np.testing.assert_allclose(clip_box([159.0, 119.0, side, side], (120, 160), 2.0), [158, 118, 2, 2])
    np.testing.assert_allclose(clip_box([-side + 0.5, 10, side, side], (120, 160), 2.0), [0, 10, 2, side])


@pytest.mark.parametrize(("side", "search", "template"), [(3, 32, 16), (4, 32, 16), (8, 32, 16), (12, 48, 24)])
def test_a_tiny_target_gets_the_minimum_context(net, side, search, template):
    t = Tracker.from_net(net, TrackConfig(min_context_side=32), backend="torch")
    box = np.array([60.0, 50.0, side, side])
    assert t._crop_window(box, 4.0, 64).side == search
    assert t._crop_window(box, 2.0, 32).side == template
    win = t._crop_window(box, 4.0, 64)
    assert win.x0 + 0.5 * win.side == pytest.approx(60 + 0.5 * side, abs=0.5)  # still centred on the target
    # Without the floor (the paper) a 3 px target has a 12 px search region.
    assert (
        Tracker.from_net(net, TrackConfig.one_pass(), backend="torch")
        ._crop_window(np.array([60, 50, 3, 3.0]), 4.0, 64)
        .side
        == 12
    )


@pytest.mark.parametrize("side", [3, 4, 6, 8])
def test_tracking_a_tiny_target_keeps_it_tiny(net, side):
    # size_lr 0: the size never moves, so the box stays side × side (today's rule makes it 10 × 10).
    f = _frame()
    for cfg, want in ((TrackConfig(size_lr=0.0, redetect=False), side), (TrackConfig.one_pass(), None)):
        t = Tracker.from_net(net, cfg, backend="torch")
        t.initialize(f, (70, 50, side, side))
        for i in range(4):
            x, y, w, h = t.track(_frame(seed=i + 1)).box
            if want is None:
                assert w >= 10 and h >= 10
            else:
                assert (w, h) == pytest.approx((side, side), abs=1e-9)
            assert x >= 0 and y >= 0 and x + w <= 160 + 1e-9 and y + h <= 120 + 1e-9


# ---------------------------------------------------------------------- penalised update
def _maps(cells, feat=8, size=(0.25, 0.25)):
    """Score, size and offset maps: zero score but at ``cells`` {(iy, ix): (score, w, h)}."""
    score = np.zeros((feat, feat), np.float32)
    sizes = np.empty((2, feat, feat), np.float32)
    sizes[0], sizes[1] = size
    for (iy, ix), (s, w, h) in cells.items():
        score[iy, ix] = s
        sizes[:, iy, ix] = (w, h)
    return EngineOutput(score, sizes, np.full((2, feat, feat), 0.5, np.float32), 6)


def _tracker_at(net, box, **changes):
    t = Tracker.from_net(net, TrackConfig(**changes), backend="torch")
    t._box = np.array(box, dtype=np.float64)
    return t


def test_the_penalty_prefers_the_candidate_of_the_previous_size(net):
    # Crop side 80 over 8 cells (10 px a cell); previous box 20×20 = 0.25 of the side.
    win = CropWindow(0.0, 0.0, 80.0, 64)
    out = _maps({(4, 4): (0.9, 0.75, 0.75), (2, 6): (0.8, 0.25, 0.25)})
    argmax = _tracker_at(net, [30, 30, 20, 20], box_update="argmax", hann_window=False)
    box, score = argmax._decode(out, win, (200, 200))
    np.testing.assert_allclose(box, [45 - 30, 45 - 30, 60, 60])  # the big one, at cell (4, 4)
    assert score == pytest.approx(0.9)
    pen = _tracker_at(net, [30, 30, 20, 20], penalty_k=0.3, window_influence=0.0)
    box, score = pen._decode(out, win, (200, 200))
    # Size ratio 3 (the padded size scales with the box): penalty exp(−0.3·2) = 0.549, 0.9·0.549 < 0.8.
    assert math.exp(-0.3 * 2) * 0.9 < 0.8
    np.testing.assert_allclose(box, [65 - 10, 25 - 10, 20, 20])  # cell (2, 6), size kept
    assert score == pytest.approx(0.9)  # the confidence is still the top of the map


def test_the_size_moves_at_a_rate_that_follows_the_score(net):
    win = CropWindow(0.0, 0.0, 80.0, 64)
    out = _maps({(4, 4): (0.5, 0.5, 0.5)})  # twice the previous 20×20, same aspect
    t = _tracker_at(net, [35, 35, 20, 20], penalty_k=0.1, size_lr=0.6, window_influence=0.3)
    box, _ = t._decode(out, win, (200, 200))
    lr = 0.6 * math.exp(-0.1 * (2 - 1)) * 0.5
    side = 20 * (1 - lr) + 40 * lr
    np.testing.assert_allclose(box, [45 - side / 2, 45 - side / 2, side, side])
    # An aspect change is penalised too: 40×20 against 20×20 is r = 2, s = sqrt((40 + 30)·(20 + 30))/40.
    out = _maps({(4, 4): (0.5, 0.5, 0.25)})
    box, _ = t._decode(out, win, (200, 200))
    s = math.sqrt(70 * 50) / 40
    lr = 0.6 * math.exp(-0.1 * (2 * s - 1)) * 0.5
    assert box[2] == pytest.approx(20 * (1 - lr) + 40 * lr) and box[3] == pytest.approx(20.0)


def test_one_pass_config_is_the_papers_tracker(net):
    cfg = TrackConfig.one_pass()
    assert (cfg.box_update, cfg.redetect, cfg.clip_margin, cfg.min_context_side) == ("argmax", False, 10.0, 0.0)
    assert TrackConfig.one_pass(search_factor=4.5).search_factor == 4.5
    over = apply_overrides(
        TrackConfig, TrackConfig(), ["box_update=argmax", "redetect=off", "clip_margin=10", "min_context_side=0"]
    )
    assert over == cfg
    with pytest.raises(ConfigError, match="box_update='best' is not one of argmax, penalty"):
        TrackConfig(box_update="best")
    with pytest.raises(ConfigError, match=r"lost_threshold=0\.7 and uncertain_threshold=0\.6"):
        TrackConfig(lost_threshold=0.7)


# ---------------------------------------------------------------------- state
def test_state_follows_the_score_history(net):
    t = Tracker.from_net(net, TrackConfig(lost_threshold=0.3, uncertain_threshold=0.5, state_window=3), backend="torch")
    t.initialize(_frame(), (40, 30, 20, 16))
    got = [t._next_state(s) for s in (0.9, 0.45, 0.2, 0.1, 0.1, 0.9, 0.9)]
    # means: 0.9, 0.675, 0.517, 0.25, 0.133, 0.367, 0.633
    assert got == ["tracked", "uncertain", "uncertain", "lost", "lost", "tracked", "tracked"]


def test_update_reports_not_ok_while_lost(net):
    f = _frame()
    t = Tracker.from_net(net, TrackConfig(lost_threshold=1.0, uncertain_threshold=1.0, redetect=False), backend="torch")
    t.init(f, (40, 30, 20, 16))
    ok, _ = t.update(f)
    assert ok is False and t.state == "lost"
    t = Tracker.from_net(net, TrackConfig(lost_threshold=0.0, uncertain_threshold=0.0), backend="torch")
    t.init(f, (40, 30, 20, 16))
    res = t.track(f)
    assert res.state == "tracked" and t.update(f)[0] is True


# ---------------------------------------------------------------------- re-detection
def test_search_tiles_cover_the_frame_within_the_budget(net):
    t = Tracker.from_net(net, TrackConfig(min_context_side=0, redetect_max_tiles=24), backend="torch")
    t._anchor = np.array([10.0, 10.0, 20.0, 20.0])  # search side 80
    tiles = t.search_tiles((240, 320))
    # stride 60: 5 columns (0, 60, .., 240), 4 rows (0, 53.3, .., 160)
    assert len(tiles) == 20 and {w.side for w in tiles} == {80.0}
    assert min(w.x0 for w in tiles) == 0 and max(w.x0 + w.side for w in tiles) == 320
    assert min(w.y0 for w in tiles) == 0 and max(w.y0 + w.side for w in tiles) == 240
    t = Tracker.from_net(net, TrackConfig(min_context_side=0, redetect_max_tiles=6), backend="torch")
    t._anchor = np.array([10.0, 10.0, 20.0, 20.0])
    tiles = t.search_tiles((240, 320))
    # 100 and 125 still need 4 × 3 tiles; 156.25 needs 3 × 2.
    assert len(tiles) == 6 and tiles[0].side == 80 * 1.25**3
    # A target as large as the frame: one tile, centred.
    t._anchor = np.array([0.0, 0.0, 300.0, 200.0])
    (tile,) = t.search_tiles((240, 320))
    assert (tile.x0, tile.y0, tile.side) == (0.0, -40.0, 320.0)


def test_batched_tiles_equal_one_crop_at_a_time_under_dynamic_exits(net):
    t = Tracker.from_net(net, TrackConfig(exit_policy="dynamic"), backend="torch")
    t.initialize(_frame(), (40, 30, 20, 16))
    crops = np.stack([_frame(64, 64, seed=s) for s in range(5)])
    batch = t.engine.run_batch(crops)
    for crop, b in zip(crops, batch, strict=True):
        one = t.engine.run(crop)
        assert b.exit_layer == one.exit_layer
        np.testing.assert_allclose(b.score_map, one.score_map, atol=1e-5)
        np.testing.assert_allclose(b.size_map, one.size_map, atol=1e-5)


def test_a_lost_track_stops_grows_its_search_then_searches_the_whole_frame(net):
    # Thresholds of 1: every frame is lost and no candidate resumes the track.
    cfg = TrackConfig(
        lost_threshold=1.0, uncertain_threshold=1.0, redetect_grow_frames=2, min_context_side=0, redetect_search="tiles"
    )
    t = Tracker.from_net(net, cfg, backend="torch")
    runs, batches = [], []
    run, run_batch = t.engine.run, t.engine.run_batch
    t.engine.run = lambda crop: runs.append(crop.shape) or run(crop)
    t.engine.run_batch = lambda crops: batches.append(crops.shape) or run_batch(crops)
    t.initialize(_frame(), (40, 30, 20, 16))
    results = [t.track(_frame(seed=i)) for i in range(1, 6)]
    assert [r.state for r in results] == ["lost"] * 5
    assert {r.box for r in results} == {(40.0, 30.0, 20.0, 16.0)}  # the box stops where it was
    # Frame 1 is the normal search; frames 2, 3 the grown ones; frames 4, 5 whole-frame searches.
    assert len(runs) == 3
    tiles = len(t.search_tiles((120, 160)))
    assert batches == [(tiles, 64, 64, 3)] * 2 and tiles > 1
    assert all(r.exit_layer in range(2, 7) for r in results)


def test_redetect_threshold_decides_when_a_candidate_resumes_the_track(net):
    # No frame is ever confident enough to be tracked (thresholds of 1), but a re-detection threshold of 0
    # lets the first grown search's candidate resume the track, at that candidate's score.
    base = {"lost_threshold": 1.0, "uncertain_threshold": 1.0, "min_context_side": 0, "redetect_search": "tiles"}
    states = {}
    for accept in (None, 0.0):
        t = Tracker.from_net(net, TrackConfig(**base, redetect_threshold=accept), backend="torch")
        t.initialize(_frame(), (40, 30, 20, 16))
        results = [t.track(_frame(seed=i)) for i in range(1, 4)]
        states[accept] = [r.state for r in results]
        if accept == 0.0:
            assert results[1].box != results[0].box  # the resumed track took the candidate's box
    assert states[None] == ["lost", "lost", "lost"]
    # Frame 1 loses the track, frame 2's grown search resumes it, frame 3's mean score is below 1 again.
    assert states[0.0] == ["lost", "tracked", "lost"]
    with pytest.raises(ConfigError, match=r"track.redetect_threshold=1.5 must lie in \[0, 1\]"):
        TrackConfig(redetect_threshold=1.5)
    assert apply_overrides(TrackConfig, TrackConfig(), ["redetect_threshold=0.45"]).redetect_threshold == 0.45


def test_redetect_off_keeps_following_the_argmax(net):
    cfg = TrackConfig(lost_threshold=1.0, uncertain_threshold=1.0, redetect=False)
    t = Tracker.from_net(net, cfg, backend="torch")
    t.initialize(_frame(), (40, 30, 20, 16))
    boxes = {t.track(_frame(seed=i)).box for i in range(1, 5)}
    assert len(boxes) > 1 and t.state == "lost"


def _scene(n, jump_at, side=30):
    """A photo patch sliding over grass that jumps across the frame at ``jump_at``."""
    from skimage import data

    bg = (cv2.resize(cv2.cvtColor(data.grass(), cv2.COLOR_GRAY2BGR), (320, 240)) * 0.5).astype(np.uint8)
    patch = cv2.resize(cv2.cvtColor(data.coffee(), cv2.COLOR_RGB2BGR)[100:300, 150:450], (side, side))
    frames, boxes = [], []
    for t in range(n):
        x, y = (100 + 2 * t, 100 + t) if t < jump_at else (240 + 2 * (t - jump_at), 30)
        f = bg.copy()
        f[y : y + side, x : x + side] = patch
        frames.append(f)
        boxes.append((x, y, side, side))
    return frames, np.array(boxes, np.float64)


def test_the_bundled_model_finds_a_target_again_after_it_jumps():
    from bdtrack.evaluation.metrics import iou
    from bdtrack.models.checkpoint import load_model

    torch.set_num_threads(1)
    bundled = load_model(None)
    frames, gt = _scene(22, 10)
    found = {}
    for redetect in (False, True):
        cfg = TrackConfig(lost_threshold=0.45, uncertain_threshold=0.6, state_window=3, redetect=redetect)
        t = Tracker.from_net(bundled, cfg, backend="torch")
        t.initialize(frames[0], gt[0])
        res = [t.track(f) for f in frames[1:]]
        ious = iou(np.array([r.box for r in res]), gt[1:])
        assert ious[:8].min() > 0.5  # held before the jump
        found[redetect] = ious[-5:]
        if redetect:
            states = [r.state for r in res]
            assert "lost" in states[9:] and states[-1] == "tracked"
    assert found[True].min() > 0.5 and found[False].max() < 0.1
