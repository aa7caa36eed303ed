"""Checkpoints and resuming: a run stopped anywhere and resumed ends with the weights of an unbroken run."""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import pytest
import torch
from tests.training.train_helpers import batch_source, replace_train, tiny_run

from bdtrack.models.checkpoint import load_model, read_checkpoint
from bdtrack.models.run_folder import (
    ResumeError,
    checkpoint_name,
    latest_checkpoint,
    list_checkpoints,
    load_training_checkpoint,
)
from bdtrack.training.checkpoint import capture_rng, prune_checkpoints, restore_rng
from bdtrack.training.hooks import StopAtStep
from bdtrack.training.runner import train_run


def _run(cfg, run_dir: Path, resume=None, stop_at: int | None = None):
    hooks = [StopAtStep(stop_at)] if stop_at is not None else []
    return train_run(cfg, run_dir, resume=resume, batches=batch_source(cfg), extra_hooks=hooks)


def _final(run_dir: Path) -> dict:
    return load_training_checkpoint(latest_checkpoint(run_dir))


def _assert_same(a: dict, b: dict) -> None:
    assert a["global_step"] == b["global_step"] and a["epoch"] == b["epoch"]
    assert a["state_dict"].keys() == b["state_dict"].keys()
    for k in a["state_dict"]:
        assert torch.equal(a["state_dict"][k], b["state_dict"][k]), k
    sa, sb = a["optimizer"]["state"], b["optimizer"]["state"]
    assert sa.keys() == sb.keys()
    for i in sa:
        for k in sa[i]:
            assert torch.equal(sa[i][k], sb[i][k]), (i, k)
    assert a["scheduler"] == b["scheduler"]


@pytest.fixture(scope="module")
def straight(tmp_path_factory: pytest.TempPathFactory) -> tuple:
    # drop_path > 0: the steps draw from the global torch generator, whose state the checkpoint restores.
    # Bit-exact resuming needs the same thread count (float sums are split by thread): set it.
    cfg = tiny_run(model={"drop_path": 0.1}, deterministic=True, mbrv=True, epochs=2, threads=1)
    run_dir = tmp_path_factory.mktemp("straight")
    _run(cfg, run_dir)
    return cfg, run_dir, _final(run_dir)


def test_epoch_resume_matches_straight_run(straight: tuple, tmp_path: Path) -> None:
    cfg, _, ref = straight
    _run(replace_train(cfg, epochs=1), tmp_path)
    assert [c[:2] for c in list_checkpoints(tmp_path)] == [(1, 0)]
    result = _run(cfg, tmp_path, resume="auto")
    assert result.resumed_from is not None and result.resumed_from.name == checkpoint_name(1, 0)
    _assert_same(_final(tmp_path), ref)


def test_mid_epoch_kill_and_resume_matches_straight_run(straight: tuple, tmp_path: Path) -> None:
    cfg, _, ref = straight
    # Stop (as a kill would) after global step 3 = epoch 1, step 1; checkpoints every step.
    every = replace_train(cfg, checkpoint_every_steps=1)
    _run(every, tmp_path, stop_at=3)
    assert list_checkpoints(tmp_path)[-1][:2] == (1, 1)
    _run(every, tmp_path, resume="auto")
    _assert_same(_final(tmp_path), ref)
    steps = [
        json.loads(line)["global_step"]
        for line in (tmp_path / "metrics.jsonl").read_text().splitlines()
        if json.loads(line)["type"] == "step"
    ]
    assert steps == [1, 2, 3, 4]


def test_kill_between_checkpoints_redoes_the_lost_steps(straight: tuple, tmp_path: Path) -> None:
    cfg, _, ref = straight
    _run(cfg, tmp_path, stop_at=3)  # the last checkpoint is the end of epoch 0; step 3 is lost
    assert list_checkpoints(tmp_path)[-1][:2] == (1, 0)
    records = (tmp_path / "metrics.jsonl").read_text().splitlines()
    assert json.loads(records[-1])["global_step"] == 3
    _run(cfg, tmp_path, resume=str(tmp_path))
    _assert_same(_final(tmp_path), ref)


def test_resume_removes_interrupted_writes_and_a_run_without_checkpoint_starts_its_metrics_afresh(
    straight: tuple, tmp_path: Path
) -> None:
    cfg, _, _ = straight
    one = replace_train(cfg, epochs=1)
    _run(one, tmp_path, stop_at=1)  # killed before its first checkpoint: one step record, no checkpoint
    assert list_checkpoints(tmp_path) == []
    assert [json.loads(r)["global_step"] for r in (tmp_path / "metrics.jsonl").read_text().splitlines()] == [1]
    folder = tmp_path / "checkpoints"
    folder.mkdir(exist_ok=True)
    stale = [folder / f".{checkpoint_name(0, 1)}.0badc0de.tmp", tmp_path / ".metrics.jsonl.12345678.tmp"]
    for path in stale:
        path.write_bytes(b"cut short by a kill")
    keep = folder / "notes.tmp"  # not one of our temporary names
    keep.write_text("mine")
    _run(one, tmp_path, resume="auto")
    assert not any(p.exists() for p in stale) and keep.read_text() == "mine"
    records = [json.loads(r) for r in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    steps = [r["global_step"] for r in records if r["type"] == "step"]
    assert steps == list(range(1, cfg.steps_per_epoch + 1))  # the killed run's step 1 is not kept twice


def test_training_checkpoint_is_a_model_file(straight: tuple) -> None:
    cfg, run_dir, ckpt = straight
    path = latest_checkpoint(run_dir)
    _, model_cfg, meta = read_checkpoint(path)
    assert meta["format"] == "bdtrack-train" and model_cfg["embed_dim"] == cfg.model.embed_dim
    net = load_model(path)
    for k, v in net.state_dict().items():
        assert torch.equal(v, ckpt["state_dict"][k])
    assert ckpt["run_config"]["train"]["lr"] == cfg.train.lr
    assert (run_dir / "config.yaml").is_file()
    env = json.loads((run_dir / "env.json").read_text())
    assert env["bdtrack"] and env["torch"] and env["world_size"] == 1


def test_fresh_run_refuses_a_used_folder(straight: tuple) -> None:
    cfg, run_dir, _ = straight
    with pytest.raises(ResumeError, match="already has checkpoints"):
        _run(cfg, run_dir, resume=None)
    with pytest.raises(ResumeError, match="neither 'auto'"):
        _run(cfg, run_dir, resume=str(run_dir / "nope.pt"))


def test_rng_roundtrip_through_a_checkpoint_file(tmp_path: Path) -> None:
    torch.manual_seed(1)
    np.random.seed(2)
    random.seed(3)
    state = capture_rng()
    torch.save(state, tmp_path / "rng.pt")
    expect = (torch.rand(3), np.random.rand(3), random.random())
    restore_rng(torch.load(tmp_path / "rng.pt", weights_only=True))
    got = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(expect[0], got[0]) and np.array_equal(expect[1], got[1]) and expect[2] == got[2]


def test_latest_skips_broken_and_temporary_files(tmp_path: Path) -> None:
    folder = tmp_path / "checkpoints"
    folder.mkdir()
    (folder / checkpoint_name(3, 0)).write_bytes(b"cut short")
    (folder / f".{checkpoint_name(4, 0)}.abc.tmp").write_bytes(b"half")
    assert latest_checkpoint(tmp_path) is None
    with pytest.raises(ResumeError, match="cannot be read"):
        load_training_checkpoint(folder / checkpoint_name(3, 0))


def test_prune_keeps_last_and_milestones(tmp_path: Path) -> None:
    folder = tmp_path / "checkpoints"
    folder.mkdir()
    for e, s in [(1, 0), (2, 0), (2, 5), (3, 0), (4, 0), (4, 5)]:
        (folder / checkpoint_name(e, s)).write_bytes(b"x")
    deleted = prune_checkpoints(tmp_path, keep_last=2, keep_every_epochs=2)
    assert sorted(p.name for p in deleted) == [checkpoint_name(1, 0), checkpoint_name(2, 5), checkpoint_name(3, 0)]
    assert [c[:2] for c in list_checkpoints(tmp_path)] == [(2, 0), (4, 0), (4, 5)]


def test_real_pipeline_resumes_inside_an_epoch(tmp_path: Path) -> None:
    """The data side's loader (one worker, re-pointed per epoch) continues mid-epoch with the same pairs."""
    from tests.training.got10k_tree import write_got10k_tree

    from bdtrack.data.config import DatasetEntry

    root = write_got10k_tree(tmp_path / "got10k", sequences=2)
    cfg = tiny_run(
        data=dict(
            datasets=(DatasetEntry("got10k", root=str(root), split="train"),), samples_per_epoch=12, num_workers=1
        ),
        deterministic=True,
        mbrv=True,
        epochs=2,
        threads=1,
        checkpoint_every_steps=1,
    )
    train_run(cfg, tmp_path / "straight", resume=None)
    train_run(cfg, tmp_path / "broken", resume=None, extra_hooks=[StopAtStep(5)])  # epoch 1, step 2 of 3
    assert list_checkpoints(tmp_path / "broken")[-1][:2] == (1, 2)
    train_run(cfg, tmp_path / "broken", resume="auto")
    _assert_same(_final(tmp_path / "broken"), _final(tmp_path / "straight"))
