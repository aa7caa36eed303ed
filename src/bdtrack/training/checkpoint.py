"""Training checkpoints: everything to resume a run exactly, readable with ``torch.load(weights_only=True)``.

A checkpoint is a plain dict (no pickled objects):

* ``format: "bdtrack-train"``, ``bdtrack_version``, ``model_config`` (dict) and ``state_dict``: what
  :func:`bdtrack.models.checkpoint.read_checkpoint` / ``load_model`` read, so a training checkpoint is
  also a model file;
* ``run_config`` (the resolved :class:`~bdtrack.training.config.RunConfig` as a dict), ``optimizer``,
  ``scheduler``, ``scaler`` (state dicts);
* ``epoch`` (the epoch in progress, 0-based), ``step_in_epoch`` (steps of it already done),
  ``global_step``;
* ``rng``: the torch CPU and CUDA generator states (uint8 tensors), numpy's MT19937 state (a tensor and
  ints) and Python's ``random`` state (a list of ints), per process.

Files live in ``RUN_DIR/checkpoints/ckpt_EEEE_SSSSSS.pt`` (epoch in progress, steps done in it) and are
written atomically (temporary file, fsync, rename), so a run killed at any moment leaves the previous
checkpoint intact. Reading them back (the folder's layout, ``load_training_checkpoint``,
``latest_checkpoint``) is :mod:`bdtrack.models.run_folder`, since a run folder also serves as weights.
"""

from __future__ import annotations

import logging
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bdtrack._version import __version__
from bdtrack.config import to_dict
from bdtrack.models.run_folder import FORMAT, list_checkpoints
from bdtrack.utils.io import atomic_write

log = logging.getLogger(__name__)


# ------------------------------------------------------------------------------------------ RNG states
def capture_rng() -> dict[str, Any]:
    """The global RNG states of torch (CPU, CUDA), numpy and Python as tensors and plain lists."""
    np_state = np.random.get_state()
    py_state = random.getstate()
    state: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "numpy": {
            "key": torch.from_numpy(np.asarray(np_state[1], dtype=np.int64)),
            "pos": int(np_state[2]),
            "has_gauss": int(np_state[3]),
            "cached_gaussian": float(np_state[4]),
        },
        "python": {"version": py_state[0], "state": list(py_state[1]), "gauss": py_state[2]},
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore_rng(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state(("MT19937", n["key"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached_gaussian"]))
    p = state["python"]
    random.setstate((p["version"], tuple(p["state"]), p["gauss"]))
    if "cuda" in state and torch.cuda.is_available():
        cuda_states = state["cuda"]
        if len(cuda_states) == torch.cuda.device_count():
            torch.cuda.set_rng_state_all(cuda_states)
        else:
            log.warning(
                "checkpoint has %d CUDA RNG states, this machine %d devices: CUDA RNG not restored",
                len(cuda_states),
                torch.cuda.device_count(),
            )


# ------------------------------------------------------------------------------------------ save / load
def save_training_checkpoint(
    path: str | Path,
    *,
    net: torch.nn.Module,
    run_config: Any,
    optimizer: torch.optim.Optimizer,
    scheduler: Any,
    scaler: Any,
    epoch: int,
    step_in_epoch: int,
    global_step: int,
    rng: list[dict[str, Any]] | dict[str, Any],
) -> Path:
    """Writes a training checkpoint atomically.

    Args:
        net: The bare network (not a DDP or training wrapper): its state dict is the model file's.
        run_config: The resolved RunConfig.
        rng: This process's :func:`capture_rng`, or a list with one per process (rank order).
    """
    path = Path(path)
    state = {k: v.detach().cpu() for k, v in net.state_dict().items()}
    payload = {
        "format": FORMAT,
        "bdtrack_version": __version__,
        "model_config": to_dict(net.cfg),
        "state_dict": state,
        "run_config": to_dict(run_config),
        "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict(),
        "scaler": scaler.state_dict() if scaler is not None and scaler.is_enabled() else {},
        "epoch": int(epoch),
        "step_in_epoch": int(step_in_epoch),
        "global_step": int(global_step),
        "rng": rng if isinstance(rng, list) else [rng],
    }
    atomic_write(path, lambda f: torch.save(payload, f))
    return path


def prune_checkpoints(run_dir: str | Path, keep_last: int, keep_every_epochs: int) -> list[Path]:
    """Deletes all but the ``keep_last`` newest checkpoints, keeping end-of-epoch ones at multiples of
    ``keep_every_epochs``; returns what it deleted."""
    found = list_checkpoints(run_dir)
    deleted = []
    for epoch, step, path in found[: max(len(found) - keep_last, 0)]:
        if keep_every_epochs and step == 0 and epoch > 0 and epoch % keep_every_epochs == 0:
            continue
        path.unlink(missing_ok=True)
        deleted.append(path)
    return deleted


def network_from_run(source: str | Path) -> tuple[torch.nn.Module, Path, dict[str, str]]:
    """The trained network of a run folder (its newest checkpoint) or of one checkpoint file.

    Returns:
        ``(net, checkpoint_path, metadata)``: the network in eval mode, the file it came from, and
        ``trained_epoch`` / ``trained_global_step`` where the checkpoint records them.
    """
    from bdtrack.models.checkpoint import CheckpointError, load_model, read_checkpoint, resolve_weights

    ckpt = resolve_weights(source)  # a run folder: its newest readable checkpoint
    _, cfg_dict, meta = read_checkpoint(ckpt)
    if cfg_dict is None:
        raise CheckpointError(f"checkpoint {str(ckpt)!r} carries no model config; it is not a bdtrack checkpoint")
    net = load_model(ckpt)
    trained = {f"trained_{key}": meta[key] for key in ("epoch", "global_step") if key in meta}
    return net.eval(), ckpt, trained
