"""The training loop: one small step, epochs around it, hooks for everything else (detectron2's style).

:meth:`Trainer.run_step` is the whole optimisation step: prepare the batch (blur, normalise), forward
under autocast, losses from the actor, backward, gradient clipping, optimiser and scaler step.
:meth:`Trainer.train_one_epoch` runs the steps of one epoch from a given step (so a run resumes inside an
epoch) and :meth:`Trainer.train` the epochs. Logging and checkpointing are :class:`HookBase` subclasses
(:mod:`bdtrack.training.hooks`).

Randomness that the step itself draws (the MBRV blur kernels) comes from a generator seeded by
(``train.seed``, global step), the same in every process, so it depends neither on where a run was
resumed nor on how many processes share the global batch.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import torch
from torch import nn

from bdtrack.training.actor import BDTrackActor
from bdtrack.training.config import RunConfig
from bdtrack.training.distributed import DistInfo
from bdtrack.training.optim import autocast

log = logging.getLogger(__name__)

Batch = dict[str, torch.Tensor]
# batches(epoch, start_step) → this process's batches of that epoch, from step ``start_step`` on.
BatchSource = Callable[[int, int], Iterable[Batch]]


class StopTraining(Exception):
    """Raised by a hook to end training early (after the current step); the run stays resumable."""


class HookBase:
    """Called around the loop; ``self.trainer`` is set when the hook is registered."""

    trainer: Trainer

    def before_train(self) -> None: ...

    def after_train(self) -> None: ...

    def before_epoch(self) -> None: ...

    def after_epoch(self) -> None: ...

    def before_step(self) -> None: ...

    def after_step(self) -> None: ...


def step_generator(seed: int, global_step: int) -> torch.Generator:
    """The (CPU) generator of the randomness drawn inside one step."""
    g = torch.Generator(device="cpu")
    g.manual_seed((seed * 1_000_003 + global_step * 7919) % (2**63 - 1))
    return g


class Trainer:
    """Owns the model, optimiser, schedule and position in the run.

    Args:
        cfg: The run config.
        net: The bare network (what checkpoints hold).
        model: What runs the forward: a :class:`~bdtrack.training.actor.TrainingModel`, possibly inside DDP.
        actor: Batch → losses.
        optimizer / scheduler / scaler: From :mod:`bdtrack.training.optim`.
        batches: ``batches(epoch, start_step)``.
        dist: This process's rank, world size and device.
        hooks: Called in order.
    """

    def __init__(
        self,
        cfg: RunConfig,
        net: nn.Module,
        model: nn.Module,
        actor: BDTrackActor,
        optimizer: torch.optim.Optimizer,
        scheduler: Any,
        scaler: torch.amp.GradScaler,
        batches: BatchSource,
        dist: DistInfo,
        hooks: Sequence[HookBase] = (),
    ) -> None:
        self.cfg = cfg
        self.net = net
        self.model = model
        self.actor = actor.to(dist.device)
        self.optimizer = optimizer
        self.scheduler = scheduler
        self.scaler = scaler
        self.batches = batches
        self.dist = dist
        self.device = dist.device
        self.hooks: list[HookBase] = []
        for h in hooks:
            self.register_hook(h)
        self.epoch = 0
        self.step_in_epoch = 0
        self.global_step = 0
        self.steps_per_epoch = cfg.steps_per_epoch
        self.stats: dict[str, torch.Tensor] = {}
        self.step_time = 0.0
        self.grad_norm: torch.Tensor | None = None

    def register_hook(self, hook: HookBase) -> None:
        hook.trainer = self
        self.hooks.append(hook)

    def _call(self, name: str) -> None:
        for h in self.hooks:
            getattr(h, name)()

    # ---------------------------------------------------------------------------------------- the step
    def run_step(self, batch: Batch) -> dict[str, torch.Tensor]:
        """One optimisation step on this process's part of the global batch; returns detached stats."""
        cfg = self.cfg.train
        self.model.train()
        gen = step_generator(cfg.seed, self.global_step) if cfg.mbrv else None
        inputs = self.actor.prepare(batch, self.device, gen)
        with autocast(cfg.amp, self.device):
            outputs = self.actor.forward(self.model, inputs)
        loss, stats = self.actor.compute_losses(batch, outputs)
        if not bool(torch.isfinite(loss)):
            shown = {k: round(float(v), 5) for k, v in stats.items()}
            raise FloatingPointError(
                f"loss is not finite at epoch {self.epoch} step {self.step_in_epoch} "
                f"(global step {self.global_step}): {shown}"
            )
        self.optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()
        if cfg.grad_clip > 0:
            self.scaler.unscale_(self.optimizer)
            self.grad_norm = torch.nn.utils.clip_grad_norm_(self.net.parameters(), cfg.grad_clip)
            stats["grad_norm"] = self.grad_norm.detach()
        self.scaler.step(self.optimizer)
        self.scaler.update()
        return stats

    # ---------------------------------------------------------------------------------------- epochs
    def train_one_epoch(self, epoch: int, start_step: int = 0) -> None:
        """Steps ``start_step`` … ``steps_per_epoch − 1`` of ``epoch``, then the LR schedule's step."""
        self.epoch, self.step_in_epoch = epoch, start_step
        self.actor.begin_epoch(epoch)
        self._call("before_epoch")
        it = iter(self.batches(epoch, start_step))
        while self.step_in_epoch < self.steps_per_epoch:
            t0 = time.perf_counter()
            try:
                batch = next(it)
            except StopIteration:
                raise RuntimeError(
                    f"the data of epoch {epoch} ended after step {self.step_in_epoch}; "
                    f"{self.steps_per_epoch} steps were expected"
                ) from None
            self._call("before_step")
            self.stats = self.run_step(batch)
            self.step_time = time.perf_counter() - t0
            self.step_in_epoch += 1
            self.global_step += 1
            self._call("after_step")
        self.scheduler.step()
        # The position now is "epoch + 1, step 0": what an end-of-epoch checkpoint records.
        self.epoch, self.step_in_epoch = epoch + 1, 0
        self._call("after_epoch")

    def train(self) -> None:
        """From the current position (``epoch``, ``step_in_epoch``) to ``train.epochs``."""
        self._call("before_train")
        try:
            while self.epoch < self.cfg.train.epochs:
                self.train_one_epoch(self.epoch, self.step_in_epoch)
        except StopTraining:
            log.info("training stopped by a hook at epoch %d step %d", self.epoch, self.step_in_epoch)
        finally:
            self._call("after_train")
