"""``bdtrack train`` and ``bdtrack export-weights`` end to end on a GOT-10k-layout tree."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import yaml
from tests.training.got10k_tree import write_got10k_tree
from tests.training.train_helpers import tiny_run

from bdtrack.cli.main import main
from bdtrack.config import to_dict
from bdtrack.data.config import DatasetEntry
from bdtrack.models import build_model
from bdtrack.models.checkpoint import load_model, read_checkpoint
from bdtrack.models.run_folder import latest_checkpoint, list_checkpoints, load_training_checkpoint


@pytest.fixture(scope="module")
def config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("cli")
    root = write_got10k_tree(tmp / "got10k", sequences=2)
    cfg = tiny_run(
        data=dict(
            datasets=(DatasetEntry("got10k", root=str(root), split="train"),), samples_per_epoch=8, num_workers=0
        ),
        epochs=1,
        batch_size=4,
        mbrv=True,
    )
    path = tmp / "tiny.yaml"
    path.write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    return path


def test_train_resume_export(config: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    run = tmp_path / "run"
    assert main(["train", str(config), "--out", str(run), "train.log_every_steps=1"]) == 0
    assert "last checkpoint" in capsys.readouterr().out
    assert [c[:2] for c in list_checkpoints(run)] == [(1, 0)]
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved["train"]["log_every_steps"] == 1 and saved["model"]["depth"] == 4
    # A second fresh start into the same folder is refused; --resume auto continues to the new epoch count.
    assert main(["train", str(config), "--out", str(run)]) == 1
    assert "already has checkpoints" in capsys.readouterr().err
    assert main(["train", str(run / "config.yaml"), "--out", str(run), "--resume", "auto", "train.epochs=2"]) == 0
    ckpt = load_training_checkpoint(latest_checkpoint(run))
    assert (ckpt["epoch"], ckpt["global_step"]) == (2, 4)
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["global_step"] for r in records if r["type"] == "step"] == [1, 2, 3, 4]
    assert [r["epoch"] for r in records if r["type"] == "epoch"] == [0, 1]

    out = tmp_path / "model.safetensors"
    assert main(["export-weights", str(run), str(out)]) == 0
    state, cfg, meta = read_checkpoint(out)
    assert set(state) == set(ckpt["state_dict"]) and cfg["depth"] == 4
    assert meta["source_checkpoint"] == latest_checkpoint(run).name and meta["trained_global_step"] == "4"
    for k, v in state.items():
        assert torch.equal(v, ckpt["state_dict"][k]), k
    half = tmp_path / "model_half.safetensors"
    assert main(["export-weights", str(latest_checkpoint(run)), str(half), "--half"]) == 0
    assert half.stat().st_size < 0.6 * out.stat().st_size
    net = load_model(half)
    assert torch.allclose(net.state_dict()["box_head.conv5_ctr.weight"], state["box_head.conv5_ctr.weight"], atol=1e-3)
    assert main(["export-weights", str(tmp_path / "empty_dir_missing"), str(tmp_path / "x.safetensors")]) == 1


def test_init_from_and_pretrained(config: Path, tmp_path: Path) -> None:
    # A run that barely moves (lr 1e-12) shows what it started from.
    torch.manual_seed(5)
    donor = build_model(tiny_run().model)
    donor_file = tmp_path / "donor.pt"
    from bdtrack.models.checkpoint import save_model

    save_model(donor, donor_file)
    still = ["train.lr=1e-12", "train.weight_decay=0"]
    assert main(["train", str(config), "--out", str(tmp_path / "a"), "--init-from", str(donor_file), *still]) == 0
    got = load_training_checkpoint(latest_checkpoint(tmp_path / "a"))["state_dict"]
    for name, p in donor.named_parameters():
        torch.testing.assert_close(got[name], p.detach(), rtol=0, atol=1e-9)
    # ImageNet-style backbone file (timm names): blocks load, the head stays fresh.
    timm = {k.removeprefix("backbone."): v for k, v in donor.state_dict().items() if k.startswith("backbone.")}
    timm["cls_token"] = torch.zeros(1, 1, 32)
    torch.save(timm, tmp_path / "deit.pth")
    assert (
        main(["train", str(config), "--out", str(tmp_path / "b"), "--pretrained", str(tmp_path / "deit.pth"), *still])
        == 0
    )
    got = load_training_checkpoint(latest_checkpoint(tmp_path / "b"))["state_dict"]
    w = "backbone.blocks.1.attn.qkv.weight"
    torch.testing.assert_close(got[w], donor.state_dict()[w], rtol=0, atol=1e-9)
    assert not torch.allclose(got["box_head.conv1_ctr.0.weight"], donor.state_dict()["box_head.conv1_ctr.0.weight"])
    assert (
        main(
            [
                "train",
                str(config),
                "--out",
                str(tmp_path / "c"),
                "--pretrained",
                str(donor_file),
                "--init-from",
                str(donor_file),
            ]
        )
        == 1
    )


def test_bf16_autocast_step(config: Path, tmp_path: Path, monkeypatch, caplog) -> None:
    # As on a CPU without PyTorch bf16 kernels: the step still runs, with a warning naming the setting to use.
    monkeypatch.setattr("bdtrack.training.runner.torch_cpu_bf16", lambda: False)
    with caplog.at_level("WARNING", logger="bdtrack.training.runner"):
        assert main(["train", str(config), "--out", str(tmp_path / "r"), "train.amp=bf16", "train.progress=true"]) == 0
    assert any("use train.amp=none on this CPU" in r.getMessage() for r in caplog.records)
    rec = [json.loads(line) for line in (tmp_path / "r" / "metrics.jsonl").read_text().splitlines()][-1]
    assert rec["type"] == "epoch" and rec["loss"] is not None and rec["loss"] > 0
    assert main(["train", str(config), "--out", str(tmp_path / "f"), "train.amp=fp16"]) == 1


def test_train_help_names_every_packaged_preset(capsys):
    from importlib import resources

    folder = resources.files("bdtrack") / "configs"
    shipped = sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert len(shipped) >= 6 and all(name in text for name in shipped), shipped
