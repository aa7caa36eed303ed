"""Optimiser groups, schedule, AMP switches; run configs, presets and overrides."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tests.training.train_helpers import tiny_model

from bdtrack.config import ConfigError
from bdtrack.models import build_model
from bdtrack.training.config import RunConfig, TrainConfig, load_run_config, preset_names
from bdtrack.training.optim import autocast_dtype, build_optimizer, build_scaler, build_scheduler, param_groups

REPO = Path(__file__).resolve().parents[2]


def test_param_groups_backbone_multiplier() -> None:
    net = build_model(tiny_model())
    groups = {g["name"]: g for g in param_groups(net, TrainConfig())}
    assert groups["head"]["lr"] == pytest.approx(4e-4) and groups["backbone"]["lr"] == pytest.approx(4e-5)
    names = {id(p): n for n, p in net.named_parameters()}
    backbone = {names[id(p)] for p in groups["backbone"]["params"]}
    head = {names[id(p)] for p in groups["head"]["params"]}
    assert backbone == {n for n in names.values() if n.startswith("backbone.")}
    assert any(n.startswith("exit_gates.") for n in head) and any(n.startswith("box_head.") for n in head)
    assert not backbone & head and len(backbone) + len(head) == len(names)
    opt = build_optimizer(net, TrainConfig())
    assert [g["weight_decay"] for g in opt.param_groups] == [1e-4, 1e-4]


def test_step_schedule() -> None:
    net = build_model(tiny_model())
    cfg = TrainConfig(lr_drop_epoch=3)
    opt = build_optimizer(net, cfg)
    sched = build_scheduler(opt, cfg)
    lrs = []
    for _ in range(5):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()  # no gradients: a no-op, in the order the loop uses
        sched.step()
    assert lrs == pytest.approx([4e-4, 4e-4, 4e-4, 4e-5, 4e-5])


def test_amp_modes() -> None:
    cpu = torch.device("cpu")
    assert autocast_dtype("none", cpu) is None
    assert autocast_dtype("bf16", cpu) is torch.bfloat16
    with pytest.raises(ValueError, match=r"needs a CUDA device"):
        autocast_dtype("fp16", cpu)
    assert not build_scaler("bf16", cpu).is_enabled()
    with pytest.raises(ConfigError, match=r"train.amp='fp32'"):
        TrainConfig(amp="fp32")


def test_presets_are_packaged_once() -> None:
    packaged = REPO / "src" / "bdtrack" / "configs"
    presets = {"bdtrack_deit_tiny", "bdtrack_vit_tiny", "baseline_deit_tiny", "cpu_small", "synth_bundled"}
    assert presets <= set(preset_names())
    # The README names each of them as a preset (`NAME`), so each must be packaged.
    readme = (REPO / "README.md").read_text()
    assert all(f"`{name}`" in readme for name in presets)
    # A preset is said once, in the package: the repository's configs/ holds only run configs that are not.
    repo_configs = sorted((REPO / "configs").glob("*.yaml"))
    assert repo_configs and not {p.stem for p in repo_configs} & set(preset_names())
    # Every run config (packaged or not) loads: no unknown keys, sizes consistent.
    for path in [*packaged.glob("*.yaml"), *repo_configs]:
        load_run_config(path)


def test_paper_preset_values() -> None:
    cfg = load_run_config("bdtrack_deit_tiny")
    m, d, t = cfg.model, cfg.data, cfg.train
    assert (m.embed_dim, m.depth, m.num_heads, m.template_size, m.search_size, m.deem, m.n_enf) == (
        192,
        12,
        3,
        128,
        256,
        True,
        7,
    )
    assert (t.epochs, t.batch_size, t.lr, t.backbone_lr_mult, t.weight_decay, t.lr_drop_epoch, t.grad_clip) == (
        300,
        32,
        4e-4,
        0.1,
        1e-4,
        240,
        0.1,
    )
    assert (t.mbrv, t.br_weight, t.spar_weight, t.spar_target, t.amp) == (True, 1e-4, 1e3, 0.4, "none")
    assert [e.name for e in d.datasets] == ["lasot", "got10k", "coco", "trackingnet"]
    assert d.samples_per_epoch == 60000 and cfg.steps_per_epoch == 1875
    base = load_run_config("baseline_deit_tiny")
    assert not base.model.deem and not base.train.mbrv
    assert load_run_config("bdtrack_vit_tiny").model.backbone == "vit_tiny"
    small = load_run_config("cpu_small")
    assert small.model.template_size == small.data.template_size < 128


def test_overrides_and_unknown_keys(tmp_path: Path) -> None:
    cfg = load_run_config("bdtrack_deit_tiny", ["train.lr=1e-3", "model.n_enf=5", "train.mbrv=false"])
    assert cfg.train.lr == 1e-3 and cfg.model.n_enf == 5 and cfg.train.mbrv is False
    with pytest.raises(ConfigError, match=r"unknown key.*learning_rate"):
        load_run_config("bdtrack_deit_tiny", ["train.learning_rate=1e-3"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("train:\n  epochz: 3\n")
    with pytest.raises(ConfigError, match=r"epochz.*bad\.yaml"):
        load_run_config(bad)
    with pytest.raises(ConfigError, match=r"neither a file nor a packaged preset"):
        load_run_config("no_such_preset")


def test_run_config_checks_sizes() -> None:
    with pytest.raises(ConfigError, match=r"data.search_size=256 does not match model.search_size=128"):
        load_run_config("bdtrack_deit_tiny", ["model.search_size=128"])
    with pytest.raises(ConfigError, match=r"smaller than train.batch_size"):
        load_run_config("bdtrack_deit_tiny", ["data.samples_per_epoch=8"])
    assert RunConfig().steps_per_epoch == 1875
