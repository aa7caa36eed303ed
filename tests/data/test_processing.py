"""Jittered crops, augmentation and the validity checks of one training pair."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bdtrack.data.augment import flip_box, jitter_box, roll_crop, to_float_rgb
from bdtrack.data.config import DataConfig, DatasetEntry
from bdtrack.data.crops import box_to_crop, crop_window
from bdtrack.data.processing import CropSettings, RejectedPair, grid_mask, jittered_crop, process_pair

RED, BLUE, GREY = (0, 0, 230), (230, 0, 0), 100  # BGR


def make_frame(box: np.ndarray, size: tuple[int, int] = (200, 160)) -> np.ndarray:
    """Grey frame; the target's left half red, right half blue (so flips are visible)."""
    w, h = size
    img = np.full((h, w, 3), GREY, np.uint8)
    x, y, bw, bh = (int(v) for v in box)
    img[y : y + bh, x : x + bw // 2] = RED
    img[y : y + bh, x + bw // 2 : x + bw] = BLUE
    return img


def cfg_for(**kw: object) -> DataConfig:
    base = dict(datasets=(DatasetEntry("got10k"),), template_size=32, search_size=64, patch_size=16)
    base.update(kw)
    return DataConfig(**base)


PLAIN = dict(
    gray_prob=0.0,
    joint_flip_prob=0.0,
    crop_flip_prob=0.0,
    brightness=0.0,
    search_center_jitter=0.0,
    search_scale_jitter=0.0,
)
BOX = np.array([80.0, 60.0, 40.0, 32.0])


def test_gt_box_lands_where_the_crop_geometry_says() -> None:
    frame = make_frame(BOX)
    out = process_pair(frame, BOX, frame.copy(), BOX, cfg_for(**PLAIN), np.random.default_rng(0))
    for name, factor, size in (("template", 2.0, 32), ("search", 4.0, 64)):
        win = crop_window(BOX, factor, size)
        np.testing.assert_allclose(out[f"{name}_box"], box_to_crop(BOX, win) / size, atol=1e-6)
        side = np.ceil(np.sqrt(40 * 32) * factor)
        np.testing.assert_allclose(out[f"{name}_box"][2:], [40 / side, 32 / side], atol=1e-6)
        cx, cy = out[f"{name}_box"][:2] + out[f"{name}_box"][2:] / 2
        assert abs(cx - 0.5) <= 0.5 / side + 1e-6 and abs(cy - 0.5) <= 0.5 / side + 1e-6
        # pixels: red left half, blue right half inside the box, grey outside (RGB in [0, 1])
        img = out[name]
        x1, y1, w, h = out[f"{name}_box"] * size
        row = int(y1 + h / 2)
        np.testing.assert_allclose(img[:, row, int(x1 + 0.25 * w)], [230 / 255, 0, 0], atol=0.02)
        np.testing.assert_allclose(img[:, row, int(x1 + 0.75 * w)], [0, 0, 230 / 255], atol=0.02)
        np.testing.assert_allclose(img[:, 1, 1], [GREY / 255] * 3, atol=0.02)
        assert out[f"{name}_valid"].all() and out[name].dtype == np.float32 and out[f"{name}_box"].dtype == np.float32


def test_padding_mask_marks_outside_of_the_frame() -> None:
    box = np.array([2.0, 40.0, 20.0, 20.0])  # search crop of side 80 reaches 42 px left of the frame
    frame = make_frame(box)
    crop, mask, _ = jittered_crop(frame, box, CropSettings(4.0, 80, 0.0, 0.0), np.random.default_rng(0))
    win = crop_window(box, 4.0, 80)
    assert win.x0 == -28 and mask[:, :28].sum() == 0 and mask[:, 28:].all()
    assert crop[:, :27].max() == 0  # zero padding


def test_rejections() -> None:
    frame = make_frame(BOX)
    rng = np.random.default_rng(0)
    with pytest.raises(RejectedPair, match="entirely outside the frame"):
        jittered_crop(frame, np.array([400.0, 300.0, 10.0, 10.0]), CropSettings(2.0, 32, 0, 0), rng)
    with pytest.raises(RejectedPair, match=r"crop side .* is under 1"):
        jittered_crop(frame, np.array([10.0, 10.0, 0.0, 5.0]), CropSettings(2.0, 32, 0, 0), rng)
    # Only crop columns 56..63 lie in the frame: some valid pixels, but none on the 4x4 token grid (0, 16, 32, 48).
    box = np.array([-32.0, 20.0, 16.0, 16.0])
    assert crop_window(box, 4.0, 64).x0 == -56
    with pytest.raises(RejectedPair, match="4x4 token grid is all padding"):
        jittered_crop(frame, box, CropSettings(4.0, 64, 0, 0), rng)
    np.testing.assert_array_equal(
        grid_mask(np.arange(64 * 64).reshape(64, 64), 4), np.arange(0, 64, 16)[:, None] * 64 + np.arange(0, 64, 16)
    )


def test_search_jitter_statistics() -> None:
    rng = np.random.default_rng(1)
    box = np.array([100.0, 80.0, 30.0, 20.0])
    jittered = np.stack([jitter_box(box, 3.0, 0.25, rng) for _ in range(4000)])
    log_w = np.log(jittered[:, 2] / 30.0)
    assert abs(log_w.mean()) < 0.02 and abs(log_w.std() - 0.25) < 0.02
    size_area = np.sqrt(jittered[:, 2] * jittered[:, 3])
    offset = (jittered[:, 0] + jittered[:, 2] / 2 - 115.0) / (size_area * 3.0)
    assert offset.min() >= -0.5 and offset.max() <= 0.5 and abs(offset.std() - 1 / np.sqrt(12)) < 0.01
    np.testing.assert_allclose(jitter_box(box, 0.0, 0.0, rng), box)


def test_flip_box_round_trip_and_joint_flip_geometry() -> None:
    np.testing.assert_allclose(flip_box(flip_box(BOX, 200), 200), BOX)
    np.testing.assert_allclose(flip_box(BOX, 200), [80.0, 60.0, 40.0, 32.0])  # centred: its own mirror
    box = np.array([30.0, 60.0, 40.0, 32.0])
    frame = make_frame(box)
    plain = process_pair(frame, box, frame.copy(), box, cfg_for(**PLAIN), np.random.default_rng(0))
    flipped = process_pair(
        frame, box, frame.copy(), box, cfg_for(**{**PLAIN, "joint_flip_prob": 1.0}), np.random.default_rng(0)
    )
    for name, size in (("template", 32), ("search", 64)):
        b = flipped[f"{name}_box"]
        assert abs(b[0] - (1 - plain[f"{name}_box"][0] - plain[f"{name}_box"][2])) <= 1.0 / size + 1e-6
        np.testing.assert_allclose(flipped[name], plain[name][:, :, ::-1], atol=0.05)


def _left_is_red(out: dict, name: str) -> bool:
    x1, y1, w, h = out[f"{name}_box"] * out[name].shape[-1]
    px = out[name][:, int(y1 + h / 2), int(x1 + 0.25 * w)]
    return bool(px[0] > px[2])


def _runs(n: int, **kw: object) -> list[dict]:
    frame = make_frame(BOX)
    other = make_frame(BOX)
    cfg = cfg_for(**{**PLAIN, **kw})
    return [process_pair(frame, BOX, other, BOX, cfg, np.random.default_rng([5, i])) for i in range(n)]


def test_joint_flip_applies_to_both_crops() -> None:
    outs = _runs(1000, joint_flip_prob=0.3)
    t = np.array([not _left_is_red(o, "template") for o in outs])
    s = np.array([not _left_is_red(o, "search") for o in outs])
    assert (t == s).all() and abs(t.mean() - 0.3) < 0.05


def test_crop_flips_are_independent() -> None:
    outs = _runs(1500, crop_flip_prob=0.2)
    t = np.array([not _left_is_red(o, "template") for o in outs])
    s = np.array([not _left_is_red(o, "search") for o in outs])
    assert abs(t.mean() - 0.2) < 0.04 and abs(s.mean() - 0.2) < 0.04 and abs((t & s).mean() - 0.04) < 0.02
    for o, ft in zip(outs, t, strict=True):
        if ft:  # a flipped crop carries a flipped mask and a mirrored box, still on the target
            assert _left_is_red(
                {
                    **o,
                    "template": o["template"][:, :, ::-1],
                    "template_box": np.array([1 - o["template_box"][0] - o["template_box"][2], *o["template_box"][1:]]),
                },
                "template",
            )
            break


def test_grayscale_is_joint_with_its_probability() -> None:
    outs = _runs(1200, gray_prob=0.2)
    gray_t = np.array([np.allclose(o["template"][0], o["template"][2], atol=0.02) for o in outs])
    gray_s = np.array([np.allclose(o["search"][0], o["search"][2], atol=0.02) for o in outs])
    assert (gray_t == gray_s).all() and abs(gray_t.mean() - 0.2) < 0.04


def test_brightness_is_uniform_per_crop() -> None:
    outs = _runs(1000, brightness=0.2)
    ft = np.array([o["template"][0, 1, 1] * 255 / GREY for o in outs])
    fs = np.array([o["search"][0, 1, 1] * 255 / GREY for o in outs])
    for f in (ft, fs):
        assert 0.79 < f.min() < 0.81 and 1.19 < f.max() < 1.21 and abs(f.mean() - 1.0) < 0.01
        assert abs(f.std() - 0.4 / np.sqrt(12)) < 0.01
    assert abs(np.corrcoef(ft, fs)[0, 1]) < 0.1
    bright = to_float_rgb(np.full((4, 4, 3), 240, np.uint8), 1.2)
    assert bright.max() == 1.0 and bright.shape == (3, 4, 4)


def test_default_probabilities_of_the_rolls() -> None:
    cfg = DataConfig()
    rng = np.random.default_rng(0)
    rolls = [roll_crop(rng, cfg.brightness, cfg.crop_flip_prob) for _ in range(4000)]
    assert abs(np.mean([r.flip for r in rolls]) - 0.5) < 0.03
    assert min(r.brightness for r in rolls) >= 0.8 and max(r.brightness for r in rolls) <= 1.2
    outs = _runs(800, gray_prob=cfg.gray_prob)
    gray = np.mean([np.allclose(o["template"][0], o["template"][2], atol=0.02) for o in outs])
    assert 0.02 < gray < 0.08


def test_still_image_pair_uses_one_frame() -> None:
    frame = make_frame(BOX)
    before = frame.copy()
    out = process_pair(frame, BOX, frame, BOX, cfg_for(**{**PLAIN, "joint_flip_prob": 1.0}), np.random.default_rng(0))
    np.testing.assert_array_equal(frame, before)  # the caller's frame is not modified
    assert abs(out["search_box"][0] + out["search_box"][2] / 2 - 0.5) < 0.02
    assert not _left_is_red(out, "search") and not _left_is_red(out, "template")


def test_config_rejects_bad_values() -> None:
    from bdtrack.config import ConfigError

    with pytest.raises(ConfigError, match=r"data.gray_prob=1.5 is not a probability"):
        cfg_for(gray_prob=1.5)
    with pytest.raises(ConfigError, match=r"data.search_size=70 must be a positive multiple of data.patch_size=16"):
        cfg_for(search_size=70)
    with pytest.raises(ConfigError, match="weights sum to zero"):
        cfg_for(datasets=(DatasetEntry("got10k", weight=0.0),))
    assert dataclasses.replace(cfg_for(), crop_mode="exact").crop_mode == "exact"


def test_simulated_borders_black_out_beyond_a_frame_around_the_target():
    from bdtrack.data.processing import simulate_borders

    crop = np.full((64, 64, 3), 200, np.uint8)
    mask = np.ones((64, 64), bool)
    box_norm = np.array([24, 24, 16, 16]) / 64.0  # a 16 px target in the middle
    seen_cut = set()
    for seed in range(40):
        out, keep = simulate_borders(crop, mask, box_norm, 1.5, np.random.default_rng(seed))
        assert (out[24:40, 24:40] == 200).all()  # never inside the target's box
        assert np.array_equal(out[..., 0] == 0, ~keep)  # blackened exactly where the mask says padding
        rows, cols = np.nonzero(keep)
        # The kept frame lies within 1.5 target sides (24 px) of the box on every side.
        assert rows.min() >= 24 - 24 and cols.min() >= 0 and rows.max() <= 39 + 24 and cols.max() <= 39 + 24
        for side, cut in (("left", cols.min() > 0), ("top", rows.min() > 0), ("right", cols.max() < 63)):
            if cut:
                seen_cut.add(side)
    assert seen_cut == {"left", "top", "right"}  # each side gets a border in some draws
    assert (crop == 200).all()  # the input crop is left as it was


def test_border_prob_zero_keeps_the_paper_stream():
    from bdtrack.data.config import DataConfig, DatasetEntry
    from bdtrack.data.processing import process_pair

    frame = (np.random.default_rng(1).random((120, 160, 3)) * 255).astype(np.uint8)
    box = np.array([60.0, 40.0, 30.0, 24.0])
    cfg = DataConfig(datasets=(DatasetEntry("got10k"),), template_size=32, search_size=64)
    a = process_pair(frame, box, frame, box, cfg, np.random.default_rng(5))
    b = process_pair(frame, box, frame, box, cfg, np.random.default_rng(5))
    assert np.array_equal(a["search"], b["search"])
    bordered = DataConfig(datasets=(DatasetEntry("got10k"),), template_size=32, search_size=64, border_prob=1.0)

    def padding(config: DataConfig) -> float:
        pairs = [process_pair(frame, box, frame, box, config, np.random.default_rng(s)) for s in range(12)]
        return float(np.mean([(~p["search_valid"]).mean() for p in pairs]))

    assert padding(bordered) > padding(cfg) + 0.05
