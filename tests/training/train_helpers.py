"""Tiny run configs and hand-built batches (the batch contract of the data side) for training tests.

Imported by the test modules of this folder (``from tests.training.train_helpers import ...``)."""

from __future__ import annotations

import dataclasses

import torch

from bdtrack.config import ModelConfig
from bdtrack.data.config import DataConfig, DatasetEntry
from bdtrack.training.config import RunConfig, TrainConfig


def tiny_model(**overrides: object) -> ModelConfig:
    """4 blocks, d 32, 32/64 px crops (4 + 16 tokens, 4×4 map); gates before blocks 2 and 3."""
    base = dict(
        name="tiny",
        backbone="custom",
        embed_dim=32,
        depth=4,
        num_heads=2,
        template_size=32,
        search_size=64,
        n_enf=2,
        head_channels=32,
    )
    base.update(overrides)
    return ModelConfig(**base)


def tiny_run(model: dict | None = None, data: dict | None = None, **train: object) -> RunConfig:
    m = tiny_model(**(model or {}))
    d = dict(
        datasets=(DatasetEntry("got10k", split="train"),),
        samples_per_epoch=8,
        template_size=m.template_size,
        search_size=m.search_size,
        num_workers=0,
    )
    d.update(data or {})
    t = dict(
        epochs=2, batch_size=4, progress=False, tensorboard=False, log_every_steps=1, device="cpu", keep_every_epochs=0
    )
    t.update(train)
    return RunConfig(name="tiny", model=m, data=DataConfig(**d), train=TrainConfig(**t))


def make_batch(b: int, template: int = 32, search: int = 64, seed: int = 0) -> dict[str, torch.Tensor]:
    """A batch as the data side delivers it: [0, 1] RGB crops and normalised (x1, y1, w, h) boxes, with a
    bright square at the box in the search crop so that there is something to find."""
    g = torch.Generator().manual_seed(seed)
    t = torch.rand(b, 3, template, template, generator=g) * 0.3
    s = torch.rand(b, 3, search, search, generator=g) * 0.3
    wh = 0.15 + 0.2 * torch.rand(b, 2, generator=g)
    xy = 0.1 + (0.8 - wh) * torch.rand(b, 2, generator=g)
    boxes = torch.cat([xy, wh], dim=1)
    for i in range(b):
        x0, y0, w, h = (boxes[i] * search).round().int().tolist()
        s[i, :, y0 : y0 + h, x0 : x0 + w] = torch.tensor([0.9, 0.2, 0.1]).view(3, 1, 1)
        q = template // 4
        t[i, :, q : 3 * q, q : 3 * q] = torch.tensor([0.9, 0.2, 0.1]).view(3, 1, 1)
    tbox = torch.tensor([[0.25, 0.25, 0.5, 0.5]]).repeat(b, 1)
    return {"template": t, "search": s, "template_box": tbox, "search_box": boxes}


def batch_source(cfg: RunConfig, world_size: int = 1, rank: int = 0):
    """``batches(epoch, start_step)``: a fixed, seeded batch per (epoch, step); a process gets its slice."""
    per = cfg.train.batch_size // world_size

    def batches(epoch: int, start_step: int):
        for step in range(start_step, cfg.steps_per_epoch):
            full = make_batch(
                cfg.train.batch_size, cfg.model.template_size, cfg.model.search_size, seed=1000 * epoch + step
            )
            yield {k: v[rank * per : (rank + 1) * per] for k, v in full.items()}

    return batches


def replace_train(cfg: RunConfig, **changes: object) -> RunConfig:
    return dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, **changes))
