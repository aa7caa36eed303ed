"""Optimiser, schedule and mixed precision of the recipe (AVTrack's and Aba-ViTrack's training YAML).

AdamW with two parameter groups: parameters whose name starts with ``backbone.`` at
``lr · backbone_lr_mult`` (4e-5), everything else (the center head and the DEEM exit gates) at ``lr``
(4e-4). The lineage matches names that *contain* "backbone"; in this network the two rules pick the same
parameters. Weight decay 1e-4 on every parameter (the lineage excludes none). StepLR ×0.1 at epoch 240,
stepped once per epoch.
"""

from __future__ import annotations

import contextlib

import torch
from torch import nn

from bdtrack.training.config import TrainConfig


def param_groups(net: nn.Module, cfg: TrainConfig) -> list[dict]:
    """The two AdamW groups: ``head`` (everything outside the backbone) and ``backbone``."""
    backbone, rest = [], []
    for name, p in net.named_parameters():
        if not p.requires_grad:
            continue
        (backbone if name.startswith("backbone.") else rest).append(p)
    groups = [
        {"name": "head", "params": rest, "lr": cfg.lr},
        {"name": "backbone", "params": backbone, "lr": cfg.lr * cfg.backbone_lr_mult},
    ]
    return [g for g in groups if g["params"]]


def build_optimizer(net: nn.Module, cfg: TrainConfig) -> torch.optim.AdamW:
    return torch.optim.AdamW(param_groups(net, cfg), lr=cfg.lr, weight_decay=cfg.weight_decay)


def build_scheduler(optimizer: torch.optim.Optimizer, cfg: TrainConfig) -> torch.optim.lr_scheduler.StepLR:
    return torch.optim.lr_scheduler.StepLR(optimizer, step_size=cfg.lr_drop_epoch, gamma=cfg.lr_drop_factor)


def autocast_dtype(amp: str, device: torch.device) -> torch.dtype | None:
    """The autocast dtype of ``train.amp`` on ``device`` (None = fp32), or a clear error."""
    if amp == "none":
        return None
    if amp == "fp16" and device.type != "cuda":
        raise ValueError(f"train.amp='fp16' needs a CUDA device (device is {device}); use train.amp=bf16 on CPU")
    return torch.bfloat16 if amp == "bf16" else torch.float16


def autocast(amp: str, device: torch.device) -> contextlib.AbstractContextManager:
    dtype = autocast_dtype(amp, device)
    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=dtype)


def build_scaler(amp: str, device: torch.device) -> torch.amp.GradScaler:
    """A GradScaler that is active only for fp16 (bf16 has fp32's range and needs none)."""
    return torch.amp.GradScaler(device.type, enabled=amp == "fp16")
