"""Weight loading from files the tests write: our checkpoints and OSTrack-style pickles (ImageNet files:
``test_pretrained.py``)."""

import dataclasses
import sys
import types

import pytest
import torch
from tests.conftest import tiny_model_config

from bdtrack.models import build_model
from bdtrack.models.checkpoint import CheckpointError, load_model, read_checkpoint, save_model

# ---------------------------------------------------------------- our checkpoints


@pytest.mark.parametrize("suffix", [".pt", ".safetensors"])
def test_checkpoint_round_trip(tmp_path, suffix):
    cfg = tiny_model_config(n_enf=3)
    net = build_model(cfg)
    path = save_model(net, tmp_path / f"model{suffix}")
    loaded = load_model(path)
    assert loaded.cfg == cfg
    for k, v in net.state_dict().items():
        assert torch.equal(loaded.state_dict()[k], v), k
    _, cfg_dict, meta = read_checkpoint(path)
    assert meta["format"] == "bdtrack" and cfg_dict["n_enf"] == 3


def test_half_precision_checkpoint_loads_as_float32(tmp_path):
    net = build_model(tiny_model_config())
    path = save_model(net, tmp_path / "m.safetensors", half=True)
    state, _, _ = read_checkpoint(path)
    assert state["backbone.blocks.0.attn.qkv.weight"].dtype == torch.float16
    loaded = load_model(path)
    w = loaded.backbone.blocks[0].attn.qkv.weight
    assert w.dtype == torch.float32
    torch.testing.assert_close(w, net.backbone.blocks[0].attn.qkv.weight.half().float())


def test_checkpoint_that_does_not_match_the_config(tmp_path):
    cfg = tiny_model_config()
    path = save_model(build_model(cfg), tmp_path / "m.pt")
    with pytest.raises(CheckpointError, match=r"n_enf=2 \(config asks 3\)"):
        load_model(path, config=dataclasses.replace(cfg, n_enf=3))
    # A bare state dict loaded into a different architecture: the shapes are named.
    torch.save(build_model(cfg).state_dict(), tmp_path / "bare.pt")
    with pytest.raises(CheckpointError, match="does not match the model"):
        load_model(tmp_path / "bare.pt", config=tiny_model_config(embed_dim=64))
    (tmp_path / "junk.safetensors").write_bytes(b"\x00" * 20)
    with pytest.raises(CheckpointError, match=r"junk\.safetensors"):
        load_model(tmp_path / "junk.safetensors")
    with pytest.raises(CheckpointError, match="does not exist"):
        load_model(tmp_path / "nope.pt")


def test_ostrack_style_checkpoint_needs_trust_pickle(tmp_path):
    cfg = tiny_model_config()
    net = build_model(cfg)
    theirs = {}
    for k, v in net.state_dict().items():
        if k.startswith("exit_gates."):
            b = k.split(".")[1]
            theirs[f"backbone.blocks.{b}.active_score_module.{k.split('.')[-1]}"] = v
        else:
            theirs[k] = v
    theirs["backbone.blocks.0.active_score_module.weight"] = torch.zeros(1, cfg.num_tokens)  # AVTrack has one per block
    theirs["backbone.cls_token"] = torch.zeros(1, 1, cfg.embed_dim)
    theirs["backbone.pos_embed"] = torch.zeros(1, 197, cfg.embed_dim)
    theirs["global_stat_x.dense1.weight"] = torch.zeros(4, 4)

    # A settings object from a module that will not exist at load time, as OSTrack pickles it.
    mod = types.ModuleType("lib.train.admin.settings")

    class Settings:
        pass

    Settings.__module__ = "lib.train.admin.settings"
    Settings.__qualname__ = "Settings"
    mod.Settings = Settings
    names = ["lib", "lib.train", "lib.train.admin", "lib.train.admin.settings"]
    for name in names[:-1]:
        sys.modules[name] = types.ModuleType(name)
    sys.modules[names[-1]] = mod
    try:
        settings = Settings()
        settings.env = {"workspace_dir": "/somewhere"}
        torch.save(
            {"net": theirs, "epoch": 300, "net_type": "AVTrack", "settings": settings},
            tmp_path / "AVTrack_ep0300.pth.tar",
        )
    finally:
        for name in names:
            del sys.modules[name]
    path = tmp_path / "AVTrack_ep0300.pth.tar"
    with pytest.raises(CheckpointError, match="--trust-pickle"):
        load_model(path, model=cfg)
    loaded = load_model(path, model=cfg, trust_pickle=True)
    for k, v in net.state_dict().items():
        assert torch.equal(loaded.state_dict()[k], v), k


@pytest.mark.parametrize("suffix", [".pt", ".safetensors"])
def test_saved_models_are_readable_by_others(tmp_path, suffix):
    import os
    import stat

    old = os.umask(0o022)
    try:
        path = save_model(build_model(tiny_model_config()), tmp_path / f"m{suffix}")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


# ---------------------------------------------------------------- files that must be refused with a message


@pytest.mark.parametrize("suffix", [".pt", ".safetensors"])
@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_non_finite_weights_are_refused(tmp_path, suffix, value):
    net = build_model(tiny_model_config())
    with torch.no_grad():
        net.backbone.blocks[1].mlp.fc1.weight[0, 0] = value
    path = save_model(net, tmp_path / f"diverged{suffix}")
    with pytest.raises(CheckpointError, match=r"diverged.* NaN or infinite weights in 1 tensors \(backbone.blocks.1"):
        load_model(path)


def test_trusted_pickle_with_no_matching_keys_is_refused(tmp_path):
    path = tmp_path / "other_net.pth.tar"
    torch.save({"net": {"encoder.conv1.weight": torch.zeros(2, 2)}, "net_type": "Other"}, path)
    with pytest.raises(CheckpointError, match=r"has none of the model's \d+ weights .*'encoder.conv1.weight'"):
        load_model(path, model=tiny_model_config(), trust_pickle=True)


@pytest.mark.parametrize(
    ("payload", "message"),
    [
        ({"format": "bdtrack", "model_config": {}}, "says format 'bdtrack' but holds no state_dict"),
        ({"format": "bdtrack", "state_dict": [1, 2]}, r"a state_dict that is not a dict of tensors \(list\)"),
        ({"format": "bdtrack", "state_dict": {"a": "b"}}, r"not a dict of tensors \(dict\)"),
        ({"format": "bdtrack", "state_dict": {}, "model_config": [3]}, "model_config is a list, not a mapping"),
    ],
)
def test_bdtrack_pt_without_a_usable_state_dict(tmp_path, payload, message):
    torch.save(payload, tmp_path / "broken.pt")
    with pytest.raises(CheckpointError, match=rf"broken\.pt.*{message}"):
        load_model(tmp_path / "broken.pt")


def test_safetensors_with_bad_json_metadata_names_the_file(tmp_path):
    from safetensors.torch import save_file

    state = build_model(tiny_model_config()).state_dict()
    save_file(state, str(tmp_path / "badmeta.safetensors"), metadata={"format": "bdtrack", "model_config": "{oops"})
    with pytest.raises(CheckpointError, match=r"badmeta\.safetensors'?: its model_config metadata is not JSON"):
        load_model(tmp_path / "badmeta.safetensors")


def test_weights_may_name_a_run_folder(tmp_path):
    from bdtrack.models.run_folder import CHECKPOINT_DIR, checkpoint_name

    run = tmp_path / "run"
    with pytest.raises(CheckpointError, match="does not exist"):
        load_model(run)
    (run / CHECKPOINT_DIR).mkdir(parents=True)
    with pytest.raises(CheckpointError, match=r"is a folder without a readable checkpoint in checkpoints/: pass"):
        load_model(run)
    from bdtrack.training.checkpoint import capture_rng, save_training_checkpoint

    nets = [build_model(tiny_model_config()) for _ in range(2)]  # two draws: different weights
    for step, net in enumerate(nets):
        optimizer = torch.optim.SGD(net.parameters(), lr=0.1)
        save_training_checkpoint(
            run / CHECKPOINT_DIR / checkpoint_name(0, step + 1),
            net=net,
            run_config={},
            optimizer=optimizer,
            scheduler=torch.optim.lr_scheduler.LambdaLR(optimizer, lambda _: 1.0),
            scaler=None,
            epoch=0,
            step_in_epoch=step + 1,
            global_step=step + 1,
            rng=capture_rng(),
        )
    assert not torch.equal(nets[0].box_head.conv5_size.weight, nets[1].box_head.conv5_size.weight)
    loaded = load_model(run)  # the newest checkpoint of the run
    for k, v in nets[1].state_dict().items():
        assert torch.equal(loaded.state_dict()[k], v), k


# ---------------------------------------------------------------- tracking defaults stored with the weights


@pytest.mark.parametrize("suffix", [".pt", ".safetensors"])
def test_tracking_defaults_travel_with_the_weights(tmp_path, suffix):
    net = build_model(tiny_model_config())
    assert build_model(tiny_model_config()).track_defaults == {}
    net.track_defaults = {"lost_threshold": 0.25, "state_window": 3}
    loaded = load_model(save_model(net, tmp_path / f"m{suffix}"))
    assert loaded.track_defaults == {"lost_threshold": 0.25, "state_window": 3}
    # None stored: the metadata key is absent and the loaded model has none.
    path = save_model(build_model(tiny_model_config()), tmp_path / f"plain{suffix}")
    assert "track_config" not in read_checkpoint(path)[2] and load_model(path).track_defaults == {}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('{"lost_threshold": 0.5, "uncertain_threshold": 0.2}', "lost_threshold=0.5 and uncertain_threshold=0.2"),
        ('{"exit_policy": "full"}', "set exit_policy, which a model cannot set"),
        ('{"lost_treshold": 0.3}', "unknown key\\(s\\) lost_treshold"),
        ("[0.3]", "are a list, not a mapping"),
        ("{lost", "track_config metadata\\) is not JSON"),
    ],
)
def test_bad_tracking_defaults_name_the_file(tmp_path, text, message):
    from safetensors.torch import save_file

    net = build_model(tiny_model_config())
    path = save_model(net, tmp_path / "m.safetensors")
    state, _, meta = read_checkpoint(path)
    bad = tmp_path / "bad.safetensors"
    save_file(state, str(bad), metadata={**meta, "track_config": text})
    with pytest.raises(CheckpointError, match=message) as info:
        load_model(bad)
    assert str(bad) in str(info.value)
