"""The tracker's hot path: the crop it hands the engine equals converting the whole frame first."""

import numpy as np
import pytest
from tests.conftest import tiny_model_config

from bdtrack.config import TrackConfig
from bdtrack.data.crops import crop_window, warp_crop
from bdtrack.models import build_model
from bdtrack.tracking import Tracker
from bdtrack.tracking.frames import to_rgb


def _windows(rng, hw, n=25):
    h, w = hw
    for _ in range(n):
        bw, bh = rng.uniform(4, w / 2), rng.uniform(4, h / 2)
        # Centres reach past the border so that crops are partly outside the frame.
        x, y = rng.uniform(-bw, w), rng.uniform(-bh, h)
        yield crop_window((x, y, bw, bh), 4.0, 64, str(rng.choice(["ostrack", "exact"])))


@pytest.mark.parametrize("color", ["bgr", "rgb"])
def test_search_crop_equals_converting_the_frame_first(color):
    tracker = Tracker.from_net(build_model(tiny_model_config()), TrackConfig(color=color), backend="torch")
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (90, 130, 3), dtype=np.uint8)
    for win in _windows(rng, frame.shape[:2]):
        crop, hw = tracker._search_crop(frame, win)
        assert hw == (90, 130)
        np.testing.assert_array_equal(crop, warp_crop(to_rgb(frame, color), win))


def test_other_frames_take_the_general_path_with_the_same_result():
    tracker = Tracker.from_net(build_model(tiny_model_config()), TrackConfig(), backend="torch")
    rng = np.random.default_rng(1)
    frame = rng.integers(0, 256, (90, 130, 3), dtype=np.uint8)
    win = next(_windows(rng, frame.shape[:2]))
    flipped = frame[:, ::-1]  # not contiguous
    np.testing.assert_array_equal(tracker._search_crop(flipped, win)[0], warp_crop(to_rgb(flipped), win))
    gray = frame[:, :, 0].copy()
    np.testing.assert_array_equal(tracker._search_crop(gray, win)[0], warp_crop(to_rgb(gray), win))
    with pytest.raises(ValueError, match="dtype float32"):
        tracker._search_crop(frame.astype(np.float32), win)


def test_the_crop_buffer_is_reused():
    tracker = Tracker.from_net(build_model(tiny_model_config()), TrackConfig(), backend="torch")
    frame = np.random.default_rng(2).integers(0, 256, (90, 130, 3), dtype=np.uint8)
    tracker.initialize(frame, (40, 30, 20, 16))
    seen = []
    run = tracker.engine.run
    tracker.engine.run = lambda crop: seen.append(crop) or run(crop)
    tracker.track(frame)
    tracker.track(frame)
    assert seen[0] is seen[1] is tracker._search_buf


def test_decode_gives_the_same_box_as_the_array_formula():
    from bdtrack.data.crops import clip_box, cxcywh_norm_to_image
    from bdtrack.tracking.engine import EngineOutput

    tracker = Tracker.from_net(build_model(tiny_model_config()), TrackConfig.one_pass(), backend="torch")
    tracker._box = np.array([40.0, 30.0, 20.0, 16.0])
    rng = np.random.default_rng(5)
    window = None
    for _ in range(200):
        out = EngineOutput(
            rng.random((16, 16), np.float32),
            rng.random((2, 16, 16), np.float32),
            rng.normal(0.5, 0.5, (2, 16, 16)).astype(np.float32),
            6,
        )
        win = next(_windows(rng, (90, 130), 1))
        box, score = tracker._decode(out, win, (90, 130))
        # The formula before the decode was rewritten with scalars: one small float64 array.
        window = tracker._window if window is None else window
        iy, ix = divmod(int(np.argmax(out.score_map * window)), 16)
        w, h = out.size_map[:, iy, ix]
        ox, oy = out.offset_map[:, iy, ix]
        pred = np.array([(ix + ox) / 16, (iy + oy) / 16, w, h], dtype=np.float64)
        want = clip_box(cxcywh_norm_to_image(pred, win), (90, 130), 10.0)
        np.testing.assert_array_equal(box, want)
        assert score == float(np.max(out.score_map))
