"""Whole-frame re-detection at appearance proposals (``redetect_search=proposals``, issue 13)."""

import numpy as np
import pytest
import torch
from tests.tracking.test_robust_tracking import _scene

from bdtrack.config import ConfigError, TrackConfig, apply_overrides
from bdtrack.evaluation.metrics import iou
from bdtrack.tracking import Tracker
from bdtrack.tracking.frames import to_rgb
from bdtrack.tracking.proposals import AppearanceProposals


def _inside(cx, cy, box):
    x, y, w, h = box
    return x <= cx <= x + w and y <= cy <= y + h


def test_the_first_proposal_is_the_photo_patch_where_it_jumped():
    frames, gt = _scene(12, 6)
    props = AppearanceProposals(count=3)
    props.set_template(to_rgb(frames[0], "bgr", "frame"), gt[0])
    found = props(to_rgb(frames[-1], "bgr", "frame"), gt[0])
    assert len(found) == 3
    (cx, cy, best), *others = found
    assert _inside(cx, cy, gt[-1]), (found, gt[-1])  # (250, 30) to (280, 60): across the frame from the start
    assert all(best >= v for _, _, v in others)
    # The others are at least a kernel (8 cells of 30 · 4 / 256 px: 30 px) away from the first.
    assert all(np.hypot(x - cx, y - cy) >= 30.0 - 1e-6 for x, y, _ in others)


def test_the_resized_frame_never_passes_max_side():
    props = AppearanceProposals(max_side=512)
    # A 4×4 target in a 640×360 frame would need the frame enlarged 16 times.
    assert props.scale_for((360, 640), np.array([0.0, 0.0, 4.0, 4.0])) == pytest.approx(512 / 640)
    # A 64×64 target has the kernel's scale already (256 / (4 · 64)); a 32×32 one is enlarged twice.
    assert AppearanceProposals().scale_for((360, 640), np.array([0.0, 0.0, 64.0, 64.0])) == pytest.approx(1.0)
    assert AppearanceProposals().scale_for((240, 320), np.array([0.0, 0.0, 32.0, 32.0])) == pytest.approx(2.0)
    with pytest.raises(RuntimeError, match="set_template"):
        props(np.zeros((40, 40, 3), np.uint8), np.array([0.0, 0.0, 4.0, 4.0]))
    with pytest.raises(ValueError, match="count=0"):
        AppearanceProposals(count=0)


def test_the_bundled_model_finds_the_target_again_at_a_proposal():
    from bdtrack.models.checkpoint import load_model

    torch.set_num_threads(1)
    bundled = load_model(None)
    frames, gt = _scene(22, 10)
    cfg = TrackConfig(
        lost_threshold=0.45,
        uncertain_threshold=0.6,
        state_window=3,
        redetect_grow_frames=0,
        redetect_search="proposals",
        redetect_proposals=2,
    )
    t = Tracker.from_net(bundled, cfg, backend="torch")
    batches = []
    run_batch = t.engine.run_batch
    t.engine.run_batch = lambda crops: batches.append(crops.shape) or run_batch(crops)
    t.initialize(frames[0], gt[0])
    res = [t.track(f) for f in frames[1:]]
    ious = iou(np.array([r.box for r in res]), gt[1:])
    assert ious[:8].min() > 0.5  # held before the jump
    states = [r.state for r in res]
    assert "lost" in states[9:] and states[-1] == "tracked"
    assert ious[-5:].min() > 0.5
    # Whole-frame searches ran the network on the two proposals' crops only.
    assert batches and set(batches) == {(2, 256, 256, 3)}


def test_the_search_and_the_proposal_count_are_checked():
    with pytest.raises(ConfigError, match="redetect_search='grid'"):
        apply_overrides(TrackConfig, TrackConfig(), ["redetect_search=grid"])
    with pytest.raises(ConfigError, match="redetect_proposals=0"):
        TrackConfig(redetect_proposals=0)
