"""Hooks of the training loop: metrics (JSON lines, TensorBoard, tqdm) and checkpoints.

Metrics go to ``RUN_DIR/metrics.jsonl``, one JSON object a line: ``{"type": "step", ...}`` every
``train.log_every_steps`` steps (means over the window, averaged over processes) and ``{"type": "epoch",
...}`` after each epoch. Only rank 0 writes; every rank takes part in the averaging.
"""

from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path
from typing import Any

import torch

from bdtrack.models.run_folder import CHECKPOINT_DIR, checkpoint_name
from bdtrack.training.checkpoint import capture_rng, prune_checkpoints, save_training_checkpoint
from bdtrack.training.distributed import all_reduce_mean
from bdtrack.training.loop import HookBase, StopTraining
from bdtrack.utils.io import atomic_write_text

log = logging.getLogger(__name__)

METRICS_FILE = "metrics.jsonl"


def truncate_metrics(run_dir: str | Path, global_step: int) -> int:
    """Drops records past ``global_step`` (written after the checkpoint a run resumes from); returns how
    many were dropped. Epoch records count as at the step that ended the epoch."""
    path = Path(run_dir) / METRICS_FILE
    if not path.is_file():
        return 0
    kept, dropped = [], 0
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            dropped += 1  # a line cut short by a kill
            continue
        if int(rec.get("global_step", 0)) <= global_step:
            kept.append(line)
        else:
            dropped += 1
    if dropped:
        atomic_write_text(path, "".join(k + "\n" for k in kept))
    return dropped


class MetricsHook(HookBase):
    """JSON-lines records, TensorBoard scalars when ``tensorboard`` is installed, a tqdm bar.

    Args:
        run_dir: Where ``metrics.jsonl`` and ``tb/`` go.
        log_every: Steps per record.
        tensorboard: Write TensorBoard events if the package is importable.
        progress: Show a tqdm bar.
    """

    def __init__(self, run_dir: str | Path, log_every: int, tensorboard: bool = True, progress: bool = True) -> None:
        self.run_dir = Path(run_dir)
        self.log_every = log_every
        self.want_tb = tensorboard
        self.want_bar = progress
        self._file = None
        self._tb = None
        self._bar = None
        self._window: dict[str, list[torch.Tensor]] = {}
        self._epoch_sums: dict[str, float] = {}
        self._epoch_steps = 0
        self._window_time = 0.0
        self._epoch_t0 = 0.0

    @property
    def main(self) -> bool:
        return self.trainer.dist.is_main

    def before_train(self) -> None:
        if not self.main:
            return
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._file = open(self.run_dir / METRICS_FILE, "a", buffering=1)  # noqa: SIM115 (closed in after_train)
        if self.want_tb:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:
                log.info("tensorboard is not installed: metrics go to %s only", METRICS_FILE)
            else:
                self._tb = SummaryWriter(str(self.run_dir / "tb"), purge_step=self.trainer.global_step + 1)

    def before_epoch(self) -> None:
        t = self.trainer
        self._epoch_sums, self._epoch_steps, self._epoch_t0 = {}, 0, time.perf_counter()
        self._window, self._window_time = {}, 0.0
        if self.main and self.want_bar:
            from tqdm.auto import tqdm

            self._bar = tqdm(
                total=t.steps_per_epoch,
                initial=t.step_in_epoch,
                desc=f"epoch {t.epoch + 1}/{t.cfg.train.epochs}",
                unit="step",
                dynamic_ncols=True,
                leave=False,
            )

    def after_step(self) -> None:
        t = self.trainer
        for k, v in t.stats.items():
            self._window.setdefault(k, []).append(v)
        self._window_time += t.step_time
        if self._bar is not None:
            self._bar.update(1)
        if t.step_in_epoch % self.log_every == 0 or t.step_in_epoch == t.steps_per_epoch:
            self._flush()

    def _flush(self) -> None:
        t = self.trainer
        n = len(next(iter(self._window.values()), []))
        if n == 0:
            return
        means = {k: float(torch.stack(v).float().mean()) for k, v in self._window.items()}
        means = all_reduce_mean(means, t.device)
        for k, v in means.items():
            self._epoch_sums[k] = self._epoch_sums.get(k, 0.0) + v * n
        self._epoch_steps += n
        rate = n * t.cfg.train.batch_size / max(self._window_time, 1e-9)
        self._window, self._window_time = {}, 0.0
        if not self.main:
            return
        lrs = {f"lr_{g.get('name', i)}": g["lr"] for i, g in enumerate(t.optimizer.param_groups)}
        rec = {
            "type": "step",
            "epoch": t.epoch,
            "step": t.step_in_epoch,
            "global_step": t.global_step,
            **lrs,
            **_finite(means),
            "samples_per_s": round(rate, 3),
            "time": round(time.time(), 3),
        }
        self._write(rec)
        if self._tb is not None:
            for k, v in {**means, **lrs, "samples_per_s": rate}.items():
                self._tb.add_scalar(f"train/{k}", v, t.global_step)
        if self._bar is not None:
            self._bar.set_postfix(
                loss=f"{means.get('loss', float('nan')):.4f}",
                iou=f"{means.get('iou', float('nan')):.3f}",
                sps=f"{rate:.1f}",
            )

    def after_epoch(self) -> None:
        t = self.trainer
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        if not self.main or self._epoch_steps == 0:
            return
        seconds = time.perf_counter() - self._epoch_t0
        means = {k: v / self._epoch_steps for k, v in self._epoch_sums.items()}
        rec = {
            "type": "epoch",
            "epoch": t.epoch - 1,
            "global_step": t.global_step,
            "steps": self._epoch_steps,
            **_finite(means),
            "seconds": round(seconds, 3),
            "samples_per_s": round(self._epoch_steps * t.cfg.train.batch_size / max(seconds, 1e-9), 3),
            "time": round(time.time(), 3),
        }
        self._write(rec)
        log.info(
            "epoch %d/%d: loss %.4f, iou %.3f, %.1f samples/s",
            t.epoch,
            t.cfg.train.epochs,
            means.get("loss", float("nan")),
            means.get("iou", float("nan")),
            rec["samples_per_s"],
        )

    def _write(self, rec: dict[str, Any]) -> None:
        assert self._file is not None
        self._file.write(json.dumps(rec) + "\n")

    def after_train(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        if self._file is not None:
            self._file.close()
            self._file = None
        if self._tb is not None:
            self._tb.close()
            self._tb = None


def _finite(values: dict[str, float]) -> dict[str, float | None]:
    return {k: (round(v, 6) if math.isfinite(v) else None) for k, v in values.items()}


class CheckpointHook(HookBase):
    """Writes resumable checkpoints at epoch ends and, optionally, every N steps inside an epoch.

    Every rank takes part (the RNG states of all ranks are gathered); rank 0 writes.

    Args:
        run_dir: The run folder (checkpoints go to ``run_dir/checkpoints``).
        every_epochs / every_steps / keep_last / keep_every_epochs: As in :class:`TrainConfig`.
    """

    def __init__(
        self,
        run_dir: str | Path,
        every_epochs: int = 1,
        every_steps: int = 0,
        keep_last: int = 3,
        keep_every_epochs: int = 0,
    ) -> None:
        self.run_dir = Path(run_dir)
        self.every_epochs = every_epochs
        self.every_steps = every_steps
        self.keep_last = keep_last
        self.keep_every_epochs = keep_every_epochs
        self.last_saved: Path | None = None

    def after_step(self) -> None:
        t = self.trainer
        if self.every_steps and t.step_in_epoch % self.every_steps == 0 and t.step_in_epoch < t.steps_per_epoch:
            self.save()

    def after_epoch(self) -> None:
        t = self.trainer
        if t.epoch % self.every_epochs == 0 or t.epoch >= t.cfg.train.epochs:
            self.save()

    def save(self) -> Path | None:
        t = self.trainer
        rng = _gather_rng()
        if not t.dist.is_main:
            return None
        path = self.run_dir / CHECKPOINT_DIR / checkpoint_name(t.epoch, t.step_in_epoch)
        save_training_checkpoint(
            path,
            net=t.net,
            run_config=t.cfg,
            optimizer=t.optimizer,
            scheduler=t.scheduler,
            scaler=t.scaler,
            epoch=t.epoch,
            step_in_epoch=t.step_in_epoch,
            global_step=t.global_step,
            rng=rng,
        )
        self.last_saved = path
        for old in prune_checkpoints(self.run_dir, self.keep_last, self.keep_every_epochs):
            log.debug("deleted old checkpoint %s", old)
        log.info("checkpoint %s", path)
        return path


def _gather_rng() -> list[dict[str, Any]]:
    import torch.distributed as dist

    state = capture_rng()
    if not (dist.is_available() and dist.is_initialized()) or dist.get_world_size() == 1:
        return [state]
    gathered: list[Any] = [None] * dist.get_world_size()
    dist.all_gather_object(gathered, state)
    return gathered


class StopAtStep(HookBase):
    """Ends training after a given global step, as if the process had been killed right after it
    (used by tests and quick trials; with checkpoints every step this is exactly a kill)."""

    def __init__(self, global_step: int) -> None:
        self.stop_step = global_step

    def after_step(self) -> None:
        if self.trainer.global_step >= self.stop_step:
            raise StopTraining
