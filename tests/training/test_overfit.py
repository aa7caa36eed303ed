"""The whole training side learns: a few pairs from a GOT-10k-layout tree, through the real data pipeline,
overfitted by the real step (DEEM and MBRV on)."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import torch
from tests.training.got10k_tree import write_got10k_tree
from tests.training.train_helpers import tiny_run

from bdtrack.data.config import DatasetEntry
from bdtrack.data.sampler import build_loader
from bdtrack.models.checkpoint import load_model
from bdtrack.models.preprocess import ImageNormalize
from bdtrack.training.losses import box_cxcywh_to_xyxy, box_xywh_to_xyxy, giou_loss
from bdtrack.training.runner import train_run

STEPS = 150
PAIRS = 8


def test_overfit_a_few_pairs(tmp_path: Path) -> None:
    root = write_got10k_tree(tmp_path / "got10k")
    cfg = tiny_run(
        model=dict(
            embed_dim=64,
            depth=4,
            num_heads=2,
            patch_size=8,
            template_size=32,
            search_size=64,
            n_enf=2,
            head_channels=64,
        ),
        data=dict(
            datasets=(DatasetEntry("got10k", root=str(root), split="train"),),
            samples_per_epoch=STEPS * PAIRS,
            num_workers=0,
        ),
        epochs=1,
        batch_size=PAIRS,
        lr=1e-3,
        backbone_lr_mult=1.0,
        log_every_steps=1,
        mbrv=True,
        checkpoint_every_epochs=1,
    )
    assert cfg.model.deem
    batch = next(iter(build_loader(cfg.data, batch_size=PAIRS)))
    result = train_run(cfg, tmp_path / "run", resume=None, batches=lambda e, s: itertools.repeat(batch, STEPS - s))

    records = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    steps = [r for r in records if r["type"] == "step"]
    first, last = steps[0]["loss"], steps[-1]["loss"]
    assert last < 0.5 * first, (first, last)

    net = load_model(result.checkpoint).eval()
    norm = ImageNormalize()
    with torch.no_grad():
        out = net(norm(batch["template"]), norm(batch["search"]))
    _, iou = giou_loss(box_cxcywh_to_xyxy(out["pred_boxes"]), box_xywh_to_xyxy(batch["search_box"]).clamp(0, 1))
    assert bool((iou > 0.5).all()), iou.tolist()
