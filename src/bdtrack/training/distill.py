"""Pretraining DeiT-tiny by distillation from the ImageNet EfficientNet-Lite0 (the real-video issue's
second road).

No DeiT weights exist offline; the ImageNet EfficientNet-Lite0 of the PyPI wheel does. The student
(:class:`bdtrack.models.deit_features.DeitFeatures`) learns to reproduce the teacher's stride-16 feature
map (block 10, 112 channels, per-channel standardised) on heavily augmented crops of every photograph
given: random resized crops (1/30 of the photo to all of it), photo cut-outs pasted on them, flips,
colour, grey, Gaussian and motion blur, noise. Teacher and student see the same crop (a consistent
teacher), the loss is the mean squared error of the standardised maps. Feature distillation rather than
DeiT's logit token: the tracker needs dense features, and the wheel's teacher is read to stride 16 only.

Resumable: ``checkpoint.pt`` (student, optimiser, step, the teacher's channel statistics) every
``checkpoint_every`` steps, written atomically; each step draws its crops from ``(seed, step)``, so a
resumed run sees the crops an uninterrupted one would. The output ``deit_tiny_lite0.pth`` is a timm-named
state dict that ``bdtrack train <deit preset> --pretrained`` loads (its ``pos_embed`` a 16×16 grid without
prefix tokens; ``head`` is the distillation head, which the tracker's loader ignores).
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch

from bdtrack.data.blur import line_kernel
from bdtrack.data.sequence import read_frame
from bdtrack.data.stills import list_photos
from bdtrack.models.deit_features import DeitFeatures
from bdtrack.models.efficientnet import LITE_MEAN, LITE_STD, EfficientNetLiteFeatures
from bdtrack.models.preprocess import ImageNormalize
from bdtrack.utils.io import atomic_write, atomic_write_text

log = logging.getLogger(__name__)

WEIGHTS_NAME = "deit_tiny_lite0.pth"
CHECKPOINT_NAME = "checkpoint.pt"


@dataclass
class DistillConfig:
    """What one distillation run does (stored in its checkpoint and ``distill.json``).

    Args:
        steps: Optimiser steps (the cosine schedule ends there).
        batch: Crops per step at 128 px or less (a larger side s gets 1.2·batch·(128/s)², for about the same cost).
        sides: Crop sides drawn per step, with ``side_weights``.
        lr: Peak AdamW learning rate, after ``warmup`` steps.
        weight_decay: AdamW weight decay.
        paste_prob: Chance that a crop gets 1–3 photo cut-outs pasted on it (when cut-outs are given).
        seed: Seed of the crops and of the student's initial weights.
        checkpoint_every: Steps between checkpoints.
        log_every: Steps per line of the loss history.
        bf16: bf16 autocast on the CPU (AMX / AVX-512-bf16 hosts gain about 1.4×).
        depth: The student's blocks (12: DeiT-tiny; fewer only for tests).
        photos / objects: Folders of photos and of cut-outs with alpha.
    """

    steps: int = 6000
    batch: int = 32
    sides: tuple[int, ...] = (128, 192, 256)
    side_weights: tuple[float, ...] = (0.7, 0.2, 0.1)
    lr: float = 5e-4
    warmup: int = 300
    weight_decay: float = 0.05
    paste_prob: float = 0.5
    seed: int = 0
    checkpoint_every: int = 200
    log_every: int = 50
    bf16: bool = True
    depth: int = 12
    photos: list[str] = field(default_factory=list)
    objects: list[str] = field(default_factory=list)

    def check(self) -> None:
        if min(self.steps, self.batch, self.checkpoint_every, self.log_every) < 1:
            raise ValueError(
                f"steps={self.steps}, batch={self.batch}, checkpoint_every={self.checkpoint_every}, "
                f"log_every={self.log_every}: each must be ≥ 1"
            )
        if len(self.sides) != len(self.side_weights) or any(s % 16 or s < 32 for s in self.sides):
            raise ValueError(
                f"sides={self.sides} (weights {self.side_weights}): multiples of 16 from 32, one weight each"
            )
        if not 1 <= self.depth <= 12:
            raise ValueError(f"depth={self.depth}: the student has 1 to 12 blocks")
        if not self.lr > 0:
            raise ValueError(f"lr={self.lr} must be > 0")


def load_photos(folders: list[str]) -> list[np.ndarray]:
    """BGR photos of the folders, at most 1024 px a side."""
    photos = []
    for folder in folders:
        for path in list_photos(Path(folder)):
            image = read_frame(path)
            scale = 1024 / max(image.shape[:2])
            if scale < 1:
                image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            photos.append(image)
    return photos


def load_cutouts(folders: list[str]) -> list[np.ndarray]:
    """BGRA cut-outs (PNG with alpha) of the folders; images without alpha are skipped."""
    cutouts = []
    for folder in folders:
        for path in list_photos(Path(folder)):
            image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if image is not None and image.ndim == 3 and image.shape[2] == 4 and image[:, :, 3].any():
                cutouts.append(image)
    if folders and not cutouts:
        raise ValueError(f"cut-out folders {folders} hold no image with an alpha channel")
    return cutouts


def _paste(crop: np.ndarray, cutout: np.ndarray, rng: np.random.Generator) -> None:
    side = crop.shape[0]
    h, w = cutout.shape[:2]
    scale = rng.uniform(0.15, 0.7) * side / max(h, w)
    nw, nh = max(2, int(w * scale)), max(2, int(h * scale))
    obj = cv2.resize(cutout, (nw, nh), interpolation=cv2.INTER_AREA)
    if rng.random() < 0.5:
        obj = obj[:, ::-1]
    x0 = int(rng.integers(-nw // 3, side - 2 * nw // 3))
    y0 = int(rng.integers(-nh // 3, side - 2 * nh // 3))
    xs, ys = max(0, x0), max(0, y0)
    xe, ye = min(side, x0 + nw), min(side, y0 + nh)
    if xe <= xs or ye <= ys:
        return
    part = obj[ys - y0 : ye - y0, xs - x0 : xe - x0].astype(np.float32)
    alpha = part[:, :, 3:] / 255.0
    region = crop[ys:ye, xs:xe].astype(np.float32)
    crop[ys:ye, xs:xe] = (alpha * part[:, :, :3] + (1 - alpha) * region).astype(np.uint8)


def random_crop(
    photos: list[np.ndarray], cutouts: list[np.ndarray], side: int, paste_prob: float, rng: np.random.Generator
) -> np.ndarray:
    """One augmented RGB uint8 ``side``×``side`` crop."""
    photo = photos[int(rng.integers(len(photos)))]
    ph, pw = photo.shape[:2]
    area = math.exp(rng.uniform(math.log(1 / 30), 0.0)) * ph * pw
    aspect = math.exp(rng.uniform(math.log(3 / 4), math.log(4 / 3)))
    w = min(pw, max(8.0, math.sqrt(area * aspect)))
    h = min(ph, max(8.0, math.sqrt(area / aspect)))
    x = rng.uniform(0, pw - w)
    y = rng.uniform(0, ph - h)
    m = np.array([[side / w, 0, -x * side / w], [0, side / h, -y * side / h]], dtype=np.float64)
    crop = cv2.warpAffine(photo, m, (side, side), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    if cutouts and rng.random() < paste_prob:
        for _ in range(int(rng.integers(1, 4))):
            _paste(crop, cutouts[int(rng.integers(len(cutouts)))], rng)
    if rng.random() < 0.5:
        crop = crop[:, ::-1]
    img = crop.astype(np.float32)
    img = img * rng.uniform(0.6, 1.4) + rng.uniform(-40, 40)  # contrast, brightness
    grey = img.mean(axis=2, keepdims=True)
    # Grey one crop in ten, else a random saturation.
    img = np.repeat(grey, 3, axis=2) if rng.random() < 0.1 else grey + (img - grey) * rng.uniform(0.5, 1.5)
    img = np.clip(img, 0, 255)
    r = rng.random()
    if r < 0.2:
        img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.5, 2.5))
    elif r < 0.4:
        length = 2 * int(rng.integers(1, 8)) + 1
        kernel = line_kernel(length, float(rng.uniform(0, 180)), "full")
        img = cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REFLECT)
    if rng.random() < 0.2:
        img = img + rng.normal(0, rng.uniform(2, 10), img.shape).astype(np.float32)
    return cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_BGR2RGB)


def step_batch(
    cfg: DistillConfig, photos: list[np.ndarray], cutouts: list[np.ndarray], step: int, stream: int = 0
) -> torch.Tensor:
    """The crops of ``step`` as a float (B, 3, S, S) batch in [0, 1], drawn from ``(seed, stream, step)``
    (stream 0: training; 1: the teacher's channel statistics)."""
    rng = np.random.default_rng([cfg.seed, stream, step])
    weights = np.asarray(cfg.side_weights, dtype=np.float64)
    side = int(rng.choice(cfg.sides, p=weights / weights.sum()))
    n = max(2, round(cfg.batch * (128 / side) ** 2 * 1.2)) if side > 128 else cfg.batch
    crops = np.stack([random_crop(photos, cutouts, side, cfg.paste_prob, rng) for _ in range(n)])
    return torch.from_numpy(crops).permute(0, 3, 1, 2).float() / 255.0


class Teacher(torch.nn.Module):
    """The ImageNet EfficientNet-Lite0 to stride 16, frozen, on [0, 1] RGB batches."""

    def __init__(self) -> None:
        super().__init__()
        self.cnn = EfficientNetLiteFeatures(16).eval()
        self.cnn.load_lite0()
        self.cnn.requires_grad_(False)
        self.register_buffer("mean", torch.tensor(LITE_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(LITE_STD).view(1, 3, 1, 1), persistent=False)

    @torch.no_grad()
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.cnn((x - self.mean) / self.std)


def _lr_at(cfg: DistillConfig, step: int) -> float:
    if step < cfg.warmup:
        return cfg.lr * (step + 1) / cfg.warmup
    t = (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup)
    return 1e-6 + 0.5 * (cfg.lr - 1e-6) * (1 + math.cos(math.pi * min(1.0, t)))


def _save_atomic(obj: object, path: Path) -> None:
    atomic_write(path, lambda f: torch.save(obj, f))


def distill(cfg: DistillConfig, out: Path, max_steps: int | None = None) -> dict:
    """Runs (or resumes) the distillation into ``out``; returns the summary written to ``distill.json``.

    ``max_steps`` stops after that many steps of this call (the run stays resumable).
    """
    cfg.check()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    photos = load_photos(cfg.photos)
    if not photos:
        raise ValueError("distillation needs photos: give at least one folder of photos")
    cutouts = load_cutouts(cfg.objects)
    torch.manual_seed(cfg.seed)
    student = DeitFeatures(depth=cfg.depth)
    teacher = Teacher()
    normalize = ImageNormalize()  # the student sees crops as the tracker feeds them
    opt = torch.optim.AdamW(student.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    ckpt_path = out / CHECKPOINT_NAME
    step = 0
    stats: dict[str, torch.Tensor] | None = None
    history: list[dict] = []
    if ckpt_path.exists():
        try:
            state = torch.load(ckpt_path, map_location="cpu", weights_only=True)
            saved = state["config"]
        except Exception as err:  # torch raises several types for a file that is not a checkpoint
            raise ValueError(
                f"{ckpt_path} is not a distillation checkpoint ({type(err).__name__}: {err}); "
                "move it away to start afresh"
            ) from None
        mine = json.loads(json.dumps(asdict(cfg)))
        differs = {
            k: (saved.get(k), v)
            for k, v in mine.items()
            if saved.get(k) != v and k not in ("checkpoint_every", "log_every")
        }
        if differs:
            raise ValueError(f"{ckpt_path} was written by another distillation setup: {differs} (saved, given)")
        student.load_state_dict(state["student"])
        opt.load_state_dict(state["optimizer"])
        step, stats, history = int(state["step"]), state["stats"], list(state["history"])
        log.info("resumed %s at step %d", ckpt_path, step)
    if stats is None:
        # The teacher's per-channel mean and std over 8 batches: the loss weighs every channel alike.
        feats = torch.cat(
            [
                teacher(step_batch(cfg, photos, cutouts, i, stream=1)).permute(0, 2, 3, 1).reshape(-1, 112)
                for i in range(8)
            ]
        )
        stats = {"mean": feats.mean(0), "std": feats.std(0).clamp_min(1e-3)}
    mean, std = stats["mean"].view(1, -1, 1, 1), stats["std"].view(1, -1, 1, 1)

    def save() -> None:
        _save_atomic(
            {
                "config": json.loads(json.dumps(asdict(cfg))),
                "student": student.state_dict(),
                "optimizer": opt.state_dict(),
                "step": step,
                "stats": stats,
                "history": history,
            },
            ckpt_path,
        )

    student.train()
    stop = cfg.steps if max_steps is None else min(cfg.steps, step + max_steps)
    t0, running, n_run = time.time(), 0.0, 0
    while step < stop:
        x = step_batch(cfg, photos, cutouts, step)
        target = (teacher(x) - mean) / std
        for group in opt.param_groups:
            group["lr"] = _lr_at(cfg, step)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.bf16):
            pred = student(normalize(x))
        loss = (pred.float() - target).pow(2).mean()
        if not torch.isfinite(loss):
            raise RuntimeError(f"distillation loss is {loss.item()} at step {step}: lower lr={cfg.lr}")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(student.parameters(), 1.0)
        opt.step()
        step += 1
        running += loss.item()
        n_run += 1
        if step % cfg.log_every == 0 or step == stop:
            history.append(
                {"step": step, "loss": running / n_run, "lr": _lr_at(cfg, step - 1), "s": round(time.time() - t0, 1)}
            )
            log.info("step %d loss %.4f", step, running / n_run)
            print(json.dumps(history[-1]), flush=True)
            running, n_run = 0.0, 0
        if step % cfg.checkpoint_every == 0 or step == stop:
            save()
    weights = out / WEIGHTS_NAME
    _save_atomic(student.timm_state_dict(), weights)
    summary = {
        "weights": str(weights),
        "step": step,
        "steps": cfg.steps,
        "done": step >= cfg.steps,
        "photos": len(photos),
        "cutouts": len(cutouts),
        "config": json.loads(json.dumps(asdict(cfg))),
        "history": history,
    }
    atomic_write_text(out / "distill.json", json.dumps(summary, indent=1))
    return summary
