"""DeiT-tiny distilled from the ImageNet EfficientNet-Lite0: it learns, resumes, and loads as a backbone."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch

from bdtrack.config import ModelConfig
from bdtrack.models.bdtrack import BDTrackNet
from bdtrack.models.deit_features import DeitFeatures
from bdtrack.models.pretrained import PretrainedError, load_pretrained_backbone
from bdtrack.training.distill import CHECKPOINT_NAME, WEIGHTS_NAME, DistillConfig, distill, step_batch

skimage_data = pytest.importorskip("skimage.data")


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    """Three real photos of scikit-image and one cut-out (the coffee cup's centre, alpha outside a disc)."""
    root = tmp_path_factory.mktemp("photos")
    (root / "photos").mkdir()
    for name in ("astronaut", "coffee", "chelsea"):
        cv2.imwrite(
            str(root / "photos" / f"{name}.jpg"), cv2.cvtColor(getattr(skimage_data, name)(), cv2.COLOR_RGB2BGR)
        )
    (root / "objects").mkdir()
    cup = cv2.cvtColor(skimage_data.coffee()[100:300, 200:400], cv2.COLOR_RGB2BGR)
    alpha = np.zeros(cup.shape[:2], np.uint8)
    cv2.circle(alpha, (100, 100), 80, 255, -1)
    cv2.imwrite(str(root / "objects" / "cup.png"), np.dstack([cup, alpha]))
    return root


def _cfg(photos, **overrides) -> DistillConfig:
    base = dict(
        steps=12,
        batch=4,
        sides=(64,),
        side_weights=(1.0,),
        warmup=2,
        lr=1e-3,
        depth=2,
        checkpoint_every=3,
        photos=[str(photos / "photos")],
        objects=[str(photos / "objects")],
    )
    base.update(overrides)
    return DistillConfig(**base)


def test_the_student_learns_the_teacher(photos, tmp_path):
    summary = distill(_cfg(photos, steps=100, batch=8, warmup=5, lr=2e-3, log_every=20, bf16=False), tmp_path)
    losses = [row["loss"] for row in summary["history"]]
    assert summary["done"] and summary["cutouts"] == 1 and summary["photos"] == 3
    # Standardised teacher features: the untrained student's error is about 1, and it falls steadily.
    assert losses[0] > 0.95 and losses[-1] < 0.92 * losses[0], losses


def test_a_resumed_run_ends_where_an_uninterrupted_one_does(photos, tmp_path):
    whole = distill(_cfg(photos), tmp_path / "whole")
    distill(_cfg(photos), tmp_path / "parts", max_steps=5)
    state = torch.load(tmp_path / "parts" / CHECKPOINT_NAME, weights_only=True)
    assert state["step"] == 5
    parts = distill(_cfg(photos), tmp_path / "parts")
    assert parts["step"] == whole["step"] == 12
    a = torch.load(tmp_path / "whole" / WEIGHTS_NAME, weights_only=True)
    b = torch.load(tmp_path / "parts" / WEIGHTS_NAME, weights_only=True)
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)
    assert json.loads((tmp_path / "parts" / "distill.json").read_text())["step"] == 12


def test_resuming_with_another_setup_is_refused(photos, tmp_path):
    distill(_cfg(photos), tmp_path, max_steps=3)
    before = (tmp_path / CHECKPOINT_NAME).read_bytes()
    with pytest.raises(ValueError, match="lr"):
        distill(_cfg(photos, lr=5e-3), tmp_path)
    assert (tmp_path / CHECKPOINT_NAME).read_bytes() == before


def test_a_checkpoint_that_cannot_be_read_is_named_and_kept(photos, tmp_path):
    (tmp_path / CHECKPOINT_NAME).write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=f"{CHECKPOINT_NAME} is not a distillation checkpoint"):
        distill(_cfg(photos), tmp_path)
    assert (tmp_path / CHECKPOINT_NAME).read_bytes() == b"not a checkpoint"


def test_crops_are_drawn_from_seed_and_step(photos):
    from bdtrack.training.distill import load_cutouts, load_photos

    cfg = _cfg(photos)
    p, c = load_photos(cfg.photos), load_cutouts(cfg.objects)
    a, b = step_batch(cfg, p, c, 7), step_batch(cfg, p, c, 7)
    assert a.shape == (4, 3, 64, 64) and torch.equal(a, b)
    assert not torch.equal(a, step_batch(cfg, p, c, 8))


def test_bad_settings_name_the_value(photos, tmp_path):
    with pytest.raises(ValueError, match="sides=\\(60,\\)"):
        distill(_cfg(photos, sides=(60,)), tmp_path)
    with pytest.raises(ValueError, match="depth=13"):
        distill(_cfg(photos, depth=13), tmp_path)
    with pytest.raises(ValueError, match="alpha"):
        distill(_cfg(photos, objects=[str(photos / "photos")]), tmp_path)
    assert not (tmp_path / CHECKPOINT_NAME).exists()


def test_the_weights_load_into_a_deit_tiny_preset(photos, tmp_path):
    distill(_cfg(photos, steps=2), tmp_path)
    path = tmp_path / WEIGHTS_NAME
    net = BDTrackNet(ModelConfig(backbone="deit_tiny", depth=2, n_enf=1, deem=False, pos_embed_init="interpolate"))
    report = load_pretrained_backbone(net, path)
    assert "head.weight" in report.ignored and not report.unexpected
    assert {"patch_embed.proj.weight", "blocks.1.mlp.fc2.weight", "norm.weight", "pos_embed_x"} <= set(report.loaded)
    student = DeitFeatures.from_file(path)
    # The 16×16 grid resampled to the 8×8 template grid, as the student itself resamples it.
    torch.testing.assert_close(net.backbone.pos_embed_z.detach(), student.pos_for(8).detach())
    torch.testing.assert_close(net.backbone.blocks[1].mlp.fc2.weight, student.blocks[1].mlp.fc2.weight)
    assert student(torch.zeros(1, 3, 128, 128)).shape == (1, 112, 8, 8)
    assert student(torch.zeros(1, 3, 128, 128), project=False).shape == (1, 192, 8, 8)


def test_a_file_that_is_not_a_student_is_refused(tmp_path):
    path = tmp_path / "plain.pth"
    torch.save({"blocks.0.norm1.weight": torch.ones(192)}, path)
    with pytest.raises(PretrainedError, match="not a distilled DeiT-tiny"):
        DeitFeatures.from_file(path)


def test_the_command_stops_resumes_and_names_a_missing_folder(photos, tmp_path, capsys):
    from bdtrack.cli.main import main

    args = ["distill", "--photos", str(photos / "photos"), "--out", str(tmp_path), "--steps", "2", "--batch", "2"]
    assert main([*args, "--max-steps", "1", "--threads", "1"]) == 0
    assert "stopped at step 1 of 2 (rerun to resume); 3 photos, 0 cut-outs" in capsys.readouterr().out
    assert main([*args, "--threads", "1"]) == 0
    assert f"{tmp_path / WEIGHTS_NAME}: done" in capsys.readouterr().out
    missing = tmp_path / "nowhere"
    assert main(["distill", "--photos", str(missing), "--out", str(tmp_path / "x")]) == 1
    assert f"photo folder {str(missing)!r} does not exist" in capsys.readouterr().err
