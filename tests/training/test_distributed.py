"""Two CPU processes under torchrun (gloo, DDP) take the same step as one process on the same global batch."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml
from tests.training.got10k_tree import write_got10k_tree
from tests.training.train_helpers import tiny_run

from bdtrack.config import to_dict
from bdtrack.data.config import DatasetEntry
from bdtrack.models import build_model
from bdtrack.models.run_folder import latest_checkpoint, load_training_checkpoint
from bdtrack.training.config import load_run_config
from bdtrack.training.optim import param_groups

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def ddp_config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("ddp")
    root = write_got10k_tree(tmp / "got10k", sequences=3)
    # DEEM on (fresh gates exit every sample before block 3: that block is unused in the step, which DDP
    # must leave without a gradient, as one process does) and MBRV on (kernels drawn for the global batch).
    cfg = tiny_run(
        data=dict(
            datasets=(DatasetEntry("got10k", root=str(root), split="train"),), samples_per_epoch=8, num_workers=0
        ),
        epochs=1,
        batch_size=8,
        threads=1,
        mbrv=True,
    )
    path = tmp / "tiny.yaml"
    path.write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    return path


def _launch_two(config: Path, out: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO / "src")}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc-per-node",
        "2",
        "--module",
        "bdtrack",
        "train",
        str(config),
        "--out",
        str(out),
        "train.checkpoint_every_steps=0",
    ]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, cwd=REPO)


def _launch_one(config: Path, out: Path) -> subprocess.CompletedProcess:
    # The reference runs in a fresh process too, so both sides start from the same process state.
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO / "src")}
    cmd = [sys.executable, "-m", "bdtrack", "train", str(config), "--out", str(out)]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, cwd=REPO)


def test_two_processes_match_one(ddp_config: Path, tmp_path: Path) -> None:
    proc = _launch_one(ddp_config, tmp_path / "one")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    proc = _launch_two(ddp_config, tmp_path / "two")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    one = load_training_checkpoint(latest_checkpoint(tmp_path / "one"))
    two = load_training_checkpoint(latest_checkpoint(tmp_path / "two"))
    assert one["global_step"] == two["global_step"] == 1
    assert len(two["rng"]) == 2
    cfg = load_run_config(ddp_config)
    net = build_model(cfg.model)
    ids = {id(p): n for n, p in net.named_parameters()}
    names = [ids[id(p)] for g in param_groups(net, cfg.train) for p in g["params"]]
    # The same parameters were updated: a block that no process ran has no optimiser state in either.
    assert one["optimizer"]["state"].keys() == two["optimizer"]["state"].keys()
    assert len(one["optimizer"]["state"]) < len(names)
    assert not any(names[i].startswith("backbone.blocks.3.") for i in one["optimizer"]["state"])
    for i, s in one["optimizer"]["state"].items():
        # exp_avg = (1 − β1)·g after one step: the averaged gradients agree.
        g1, g2 = s["exp_avg"], two["optimizer"]["state"][i]["exp_avg"]
        torch.testing.assert_close(g2, g1, rtol=1e-4, atol=1e-10, msg=lambda m, n=names[i]: f"{n}: {m}")
        # Weights after the step. Adam's first step moves a weight by lr·g/(|g| + 1e-8): where a gradient
        # is numerically zero (|g| ~ 1e-11, e.g. conv biases in front of BatchNorm) that is rounding noise
        # scaled up to ~lr·1e-3, so weights are compared where the gradient is real (|g| > 1e-8).
        real = g1.abs() > 1e-9
        w1, w2 = one["state_dict"][names[i]], two["state_dict"][names[i]]
        torch.testing.assert_close(w2[real], w1[real], rtol=0, atol=1e-6, msg=lambda m, n=names[i]: f"{n}: {m}")
    for k in one["state_dict"]:
        if "running_" in k:  # global-batch BatchNorm statistics
            torch.testing.assert_close(two["state_dict"][k], one["state_dict"][k], rtol=1e-5, atol=1e-6)
