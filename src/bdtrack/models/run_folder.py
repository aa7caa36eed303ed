"""A training run's checkpoint folder as the model loaders read it: where the checkpoints live, their
names, the file check, and the newest one that reads back.

Here rather than in ``training/`` because a run folder is accepted wherever weights are
(:func:`bdtrack.models.checkpoint.resolve_weights`), and ``models/`` imports nothing above it. Training
writes the files (:mod:`bdtrack.training.checkpoint`, which describes their keys) and takes the folder's
layout from here.
"""

from __future__ import annotations

import logging
import pickle
import re
from pathlib import Path
from typing import Any

import torch

log = logging.getLogger(__name__)

FORMAT = "bdtrack-train"
CHECKPOINT_DIR = "checkpoints"
_NAME = re.compile(r"^ckpt_(\d{4,})_(\d{6,})\.pt$")


class ResumeError(ValueError):
    """A checkpoint that cannot be resumed from; the message names the file."""


def checkpoint_name(epoch: int, step_in_epoch: int) -> str:
    return f"ckpt_{epoch:04d}_{step_in_epoch:06d}.pt"


def load_training_checkpoint(path: str | Path) -> dict[str, Any]:
    """Reads a training checkpoint (``weights_only=True``) and checks its format."""
    path = Path(path)
    if not path.is_file():
        raise ResumeError(f"checkpoint {str(path)!r} does not exist")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, AttributeError) as err:
        raise ResumeError(f"checkpoint {str(path)!r} cannot be read: {type(err).__name__}: {err}") from None
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        fmt = obj.get("format") if isinstance(obj, dict) else type(obj).__name__
        raise ResumeError(
            f"checkpoint {str(path)!r} has format {fmt!r}, not {FORMAT!r}: it cannot be resumed "
            "(use --init-from to start a new run from its weights)"
        )
    missing = [
        k
        for k in ("state_dict", "optimizer", "scheduler", "epoch", "step_in_epoch", "global_step", "rng")
        if k not in obj
    ]
    if missing:
        raise ResumeError(f"checkpoint {str(path)!r} lacks {missing}")
    return obj


def list_checkpoints(run_dir: str | Path) -> list[tuple[int, int, Path]]:
    """(epoch, step_in_epoch, path) of the run's checkpoints, oldest first (temporary files skipped)."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    if not folder.is_dir():
        return []
    found = []
    for p in folder.iterdir():
        m = _NAME.match(p.name)
        if m:
            found.append((int(m.group(1)), int(m.group(2)), p))
    return sorted(found)


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The newest checkpoint of a run that reads back; unreadable newer ones are skipped with a warning."""
    for _, _, path in reversed(list_checkpoints(run_dir)):
        try:
            load_training_checkpoint(path)
        except ResumeError as err:
            log.warning("skipping %s", err)
            continue
        return path
    return None
