"""A training run from a :class:`RunConfig`: run folder, model, optimiser, resume, data, hooks, loop.

``train_run(cfg, run_dir, resume="auto")`` is what ``bdtrack train`` calls, in every process of a
torchrun launch. The run folder gets ``config.yaml`` (the resolved config), ``env.json`` (package
version, environment, command line, world size), ``metrics.jsonl``, ``tb/`` and ``checkpoints/``. Its
steps, in order: :func:`setup_run` (processes, checks, the checkpoint to resume), :func:`build_network`,
the optimiser, :func:`resume_state`, :func:`prepare_run_dir`, the trainer and its hooks, :func:`seed_streams`.

Starting points, which exclude each other on a fresh run and are ignored on resume:
``train.pretrained`` (ImageNet backbone, ``--pretrained``) and ``train.init_from`` (a bdtrack model or
training checkpoint, weights only, ``--init-from``). ``--resume`` restores everything: weights, optimiser,
schedule, scaler, position and RNG states.
"""

from __future__ import annotations

import json
import logging
import os
import random
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bdtrack.config import ConfigError, dump_yaml, to_dict
from bdtrack.models import build_model
from bdtrack.models.bdtrack import BDTrackNet
from bdtrack.models.run_folder import (
    CHECKPOINT_DIR,
    ResumeError,
    latest_checkpoint,
    list_checkpoints,
    load_training_checkpoint,
)
from bdtrack.training import distributed as dist_utils
from bdtrack.training.actor import BDTrackActor, TrainingModel
from bdtrack.training.checkpoint import restore_rng
from bdtrack.training.config import RunConfig
from bdtrack.training.hooks import CheckpointHook, MetricsHook, truncate_metrics
from bdtrack.training.loop import BatchSource, HookBase, Trainer
from bdtrack.training.optim import autocast_dtype, build_optimizer, build_scaler, build_scheduler
from bdtrack.utils.env import TORCH_NO_BF16, torch_cpu_bf16
from bdtrack.utils.io import atomic_write_text, remove_temporaries

log = logging.getLogger(__name__)


@dataclass
class RunResult:
    """Where a run ended: its folder, last checkpoint, position and the last epoch's metrics."""

    run_dir: Path
    checkpoint: Path | None
    epoch: int
    global_step: int
    resumed_from: Path | None


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def set_determinism(deterministic: bool) -> None:
    if deterministic:
        # cuBLAS needs this before its first use to be deterministic.
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        torch.use_deterministic_algorithms(True)
        torch.backends.cudnn.benchmark = False
        torch.backends.cudnn.deterministic = True


def resolve_resume(resume: str | None, run_dir: Path) -> Path | None:
    """``None``/``""`` → no resume; ``auto`` → the newest readable checkpoint of ``run_dir`` (None when
    there is none); a file → that checkpoint; a folder → its newest checkpoint (an error if none)."""
    if not resume:
        return None
    if resume == "auto":
        return latest_checkpoint(run_dir)
    path = Path(resume)
    if path.is_dir():
        found = latest_checkpoint(path)
        if found is None:
            raise ResumeError(f"--resume {resume!r}: the folder has no readable checkpoint in {path / 'checkpoints'}")
        return found
    if not path.is_file():
        raise ResumeError(f"--resume {resume!r} is neither 'auto', a checkpoint file nor a run folder")
    return path


def load_init_weights(net: BDTrackNet, path: str | Path) -> None:
    """``--init-from``: weights of a bdtrack model/training checkpoint (architectures must agree)."""
    from bdtrack.models.checkpoint import config_from_checkpoint, load_state, read_checkpoint

    state, cfg_dict, _ = read_checkpoint(path)
    config_from_checkpoint(cfg_dict, path, net.cfg)
    load_state(net, state, path, strict=True)
    log.info("initialised the weights from %s", path)


def load_pretrained(net: BDTrackNet, path: str | Path) -> None:
    """``--pretrained``: ImageNet weights into the backbone (head, gates, positions stay fresh)."""
    from bdtrack.models.pretrained import load_pretrained_backbone

    report = load_pretrained_backbone(net, path)
    if not any(k.startswith("blocks.") for k in report.loaded):
        raise ValueError(
            f"--pretrained {str(path)!r} holds no weights of the backbone's blocks "
            f"(unexpected keys: {report.unexpected[:6]})"
        )
    missing = [k for k in report.missing if k not in ("pos_embed_z", "pos_embed_x")]
    if missing:
        log.warning("pretrained %s lacks %d backbone tensors: %s", path, len(missing), missing[:6])
    log.info(
        "pretrained backbone from %s: %d tensors loaded, %d missing %s, %d unexpected %s",
        path,
        len(report.loaded),
        len(report.missing),
        report.missing[:4],
        len(report.unexpected),
        report.unexpected[:4],
    )


def compile_network(net: BDTrackNet) -> None:
    """``train.compile``: compile each block and the head in place (names and state dict unchanged);
    the data-dependent exit loop stays eager, and per-sample routing gives dynamic batch sizes. Under
    candidate elimination the two halves a block runs as (``attend``, ``feed_forward``) are compiled too;
    the token gathering between them stays eager."""
    for blk in net.backbone.blocks:
        blk.compile(dynamic=True)
        if net.eliminates:
            blk.attend = torch.compile(blk.attend, dynamic=True)
            blk.feed_forward = torch.compile(blk.feed_forward, dynamic=True)
    net.box_head.compile(dynamic=True)


def config_differences(old: dict[str, Any], new: dict[str, Any], prefix: str = "") -> list[str]:
    diffs = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            diffs += config_differences(a, b, f"{prefix}{key}.")
        elif a != b:
            diffs.append(f"{prefix}{key}: {a!r} → {b!r}")
    return diffs


def write_run_files(run_dir: Path, cfg: RunConfig, info: dist_utils.DistInfo, resumed_from: Path | None) -> None:
    from bdtrack.utils.env import environment_info

    run_dir.mkdir(parents=True, exist_ok=True)
    dump_yaml(cfg, run_dir / "config.yaml")
    env = {
        **environment_info(),
        "argv": sys.argv,
        "world_size": info.world_size,
        "device": str(info.device),
        "resumed_from": str(resumed_from) if resumed_from else None,
    }
    atomic_write_text(run_dir / "env.json", json.dumps(env, indent=2, default=str) + "\n")


class LoaderBatches:
    """``batches(epoch, start_step)`` over the real pipeline: one DataLoader per process, built once
    (workers persist across epochs), re-pointed with ``sampler.set_epoch(epoch, start)`` each epoch.

    Pairs depend only on (data.seed, epoch, index) (:mod:`bdtrack.data.sampler`), so a run resumed
    mid-epoch sees the same batches. The loader has a private generator (``build_loader``'s default,
    seeded with data.seed + rank): creating an iterator draws a worker base seed from it, and drawing
    from torch's global generator instead would shift the global stream by a different amount in a
    resumed run than in an unbroken one.
    """

    def __init__(self, cfg: RunConfig, info: dist_utils.DistInfo, roots: dict[str, str] | None = None) -> None:
        from bdtrack.data.sampler import build_loader, load_sources

        self.per_rank = cfg.train.batch_size // info.world_size
        self.loader = build_loader(
            cfg.data,
            rank=info.rank,
            world_size=info.world_size,
            batch_size=self.per_rank,
            device=info.device,
            sources=load_sources(cfg.data, roots),
        )

    def __call__(self, epoch: int, start_step: int) -> Any:
        self.loader.sampler.set_epoch(epoch, start_step * self.per_rank)
        return iter(self.loader)


@dataclass(frozen=True)
class RunStart:
    """Where a run starts: its processes, the torch threads to give back, and the checkpoint it resumes."""

    info: dist_utils.DistInfo
    threads_before: int
    checkpoint_path: Path | None
    checkpoint: dict | None


def setup_run(cfg: RunConfig, run_dir: Path, resume: str | None) -> RunStart:
    """Determinism, the processes, the threads; checks the settings that cannot work before anything is
    built; finds and reads the checkpoint to resume (see :func:`train_run` for ``resume``)."""
    tc = cfg.train
    set_determinism(tc.deterministic)
    info = dist_utils.init_distributed(tc.device)
    if tc.batch_size % info.world_size:
        raise ConfigError(f"train.batch_size={tc.batch_size} is not divisible by the {info.world_size} processes")
    threads_before = torch.get_num_threads()
    if tc.threads:
        torch.set_num_threads(tc.threads)
    autocast_dtype(tc.amp, info.device)  # fp16 without CUDA fails here, before anything is written
    if tc.amp == "bf16" and info.device.type == "cpu" and info.is_main and not torch_cpu_bf16():
        log.warning("train.amp=bf16: %s; use train.amp=none on this CPU", TORCH_NO_BF16)
    if tc.pretrained and tc.init_from:
        raise ConfigError("train.pretrained and train.init_from exclude each other: init_from has a trained backbone")

    ckpt_path = resolve_resume(resume, run_dir)
    if ckpt_path is None and resume not in ("auto",) and list_checkpoints(run_dir):
        raise ResumeError(
            f"run folder {str(run_dir)!r} already has checkpoints; pass --resume auto to continue "
            "it or choose another --out"
        )
    ckpt = load_training_checkpoint(ckpt_path) if ckpt_path is not None else None
    return RunStart(info, threads_before, ckpt_path, ckpt)


def build_network(cfg: RunConfig, start: RunStart) -> BDTrackNet:
    """The network on its device: the checkpoint's weights when resuming, else ``train.init_from`` or
    ``train.pretrained`` (or none)."""
    tc, info, ckpt, ckpt_path = cfg.train, start.info, start.checkpoint, start.checkpoint_path
    # The same seed on every rank builds the same network; each rank then gets its own stream.
    seed_everything(tc.seed)
    net = build_model(cfg.model)
    if ckpt is not None:
        from bdtrack.models.checkpoint import config_from_checkpoint, load_state

        config_from_checkpoint(ckpt["model_config"], ckpt_path, cfg.model)
        load_state(net, ckpt["state_dict"], ckpt_path, strict=True)
        if tc.pretrained or tc.init_from:
            log.info("resuming from %s: train.pretrained / train.init_from are not applied", ckpt_path)
    elif tc.init_from:
        load_init_weights(net, tc.init_from)
    elif tc.pretrained:
        load_pretrained(net, tc.pretrained)
    if info.distributed and tc.sync_bn:
        dist_utils.convert_sync_batchnorm(net, info.device)
    net.to(info.device)
    if tc.compile:
        compile_network(net)
    return net


def resume_state(
    cfg: RunConfig,
    start: RunStart,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    scaler: torch.amp.GradScaler,
) -> tuple[int, int, int]:
    """Loads the checkpoint's optimiser, schedule and scaler states; returns (epoch, step in epoch, global
    step) where the run starts (zeros for a fresh run)."""
    ckpt, ckpt_path = start.checkpoint, start.checkpoint_path
    if ckpt is None:
        return 0, 0, 0
    optimizer.load_state_dict(ckpt["optimizer"])
    scheduler.load_state_dict(ckpt["scheduler"])
    if ckpt.get("scaler") and scaler.is_enabled():
        scaler.load_state_dict(ckpt["scaler"])
    epoch, step_in_epoch, global_step = ckpt["epoch"], ckpt["step_in_epoch"], ckpt["global_step"]
    diffs = config_differences(ckpt.get("run_config", {}), to_dict(cfg))
    if diffs:
        log.warning("resuming with a config that differs from the checkpoint's: %s", "; ".join(diffs))
    log.info("resuming %s at epoch %d step %d (global step %d)", ckpt_path, epoch, step_in_epoch, global_step)
    return epoch, step_in_epoch, global_step


def prepare_run_dir(run_dir: Path, cfg: RunConfig, start: RunStart, global_step: int) -> None:
    """On the main process: removes the temporaries of interrupted writes, writes the run files and drops the
    metric records of steps that run again."""
    # A kill during a write leaves its temporary file (a checkpoint's is tens of MB): none is in use now.
    stale = [*remove_temporaries(run_dir), *remove_temporaries(run_dir / CHECKPOINT_DIR)]
    if stale:
        log.info("removed %d temporary files of interrupted writes: %s", len(stale), [p.name for p in stale])
    write_run_files(run_dir, cfg, start.info, start.checkpoint_path)
    # Records after the checkpoint are of steps that run again; with no checkpoint, all of them.
    dropped = truncate_metrics(run_dir, global_step if start.checkpoint is not None else -1)
    if dropped:
        log.info("dropped %d metric records written after the checkpoint the run starts from", dropped)


def seed_streams(cfg: RunConfig, start: RunStart, global_step: int) -> None:
    """The global generators of this rank: the checkpoint's states when it has one per process, else seeded
    from the seed, the position and the rank."""
    tc, info = cfg.train, start.info
    if start.checkpoint is not None:
        states = start.checkpoint["rng"]
        if len(states) == info.world_size:
            restore_rng(states[info.rank])
        else:
            log.warning(
                "checkpoint has RNG states of %d processes, this run has %d: reseeding", len(states), info.world_size
            )
            seed_everything(tc.seed + 1_000 * global_step + info.rank)
    else:
        seed_everything(tc.seed + info.rank)


def train_run(
    cfg: RunConfig,
    run_dir: str | Path,
    resume: str | None = "auto",
    batches: BatchSource | None = None,
    extra_hooks: Sequence[HookBase] = (),
    roots: dict[str, str] | None = None,
) -> RunResult:
    """Trains (or resumes) a run in this process; under torchrun every process calls it.

    Args:
        cfg: The resolved run config.
        run_dir: The run folder.
        resume: ``auto``, a checkpoint, a run folder, or None (a fresh run; refused when ``run_dir``
            already has checkpoints).
        batches: Where batches come from (default: :class:`LoaderBatches`, the real pipeline).
        roots: Dataset roots by name (``--data-root NAME=PATH``), over ``data.datasets[i].root``.
        extra_hooks: More hooks, after the metrics and checkpoint hooks.
    """
    tc = cfg.train
    run_dir = Path(run_dir)
    start = setup_run(cfg, run_dir, resume)
    info = start.info
    net = build_network(cfg, start)
    model = dist_utils.wrap_ddp(TrainingModel(net), info, find_unused_parameters=cfg.model.deem)
    optimizer = build_optimizer(net, tc)
    scheduler = build_scheduler(optimizer, tc)
    scaler = build_scaler(tc.amp, info.device)
    epoch, step_in_epoch, global_step = resume_state(cfg, start, optimizer, scheduler, scaler)
    if info.is_main:
        prepare_run_dir(run_dir, cfg, start, global_step)
    dist_utils.barrier()

    actor = BDTrackActor(
        tc, cfg.model, world_size=info.world_size, reduce_sum=dist_utils.all_reduce_sum, rank=info.rank
    )
    metrics = MetricsHook(run_dir, tc.log_every_steps, tc.tensorboard, tc.progress)
    ckpt_hook = CheckpointHook(
        run_dir, tc.checkpoint_every_epochs, tc.checkpoint_every_steps, tc.keep_last, tc.keep_every_epochs
    )
    hooks: list[HookBase] = [metrics, ckpt_hook, *extra_hooks]
    source = batches if batches is not None else LoaderBatches(cfg, info, roots)
    trainer = Trainer(cfg, net, model, actor, optimizer, scheduler, scaler, source, info, hooks)
    trainer.epoch, trainer.step_in_epoch, trainer.global_step = epoch, step_in_epoch, global_step
    seed_streams(cfg, start, global_step)  # last: everything above may have drawn from the global generators

    try:
        trainer.train()
    finally:
        torch.set_num_threads(start.threads_before)
    last = ckpt_hook.last_saved or (latest_checkpoint(run_dir) if info.is_main else None)
    return RunResult(
        run_dir=run_dir,
        checkpoint=last,
        epoch=trainer.epoch,
        global_step=trainer.global_step,
        resumed_from=start.checkpoint_path,
    )
