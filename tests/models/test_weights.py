"""Weight loading from files the tests write: ImageNet formats, our checkpoints, OSTrack-style pickles."""

import dataclasses
import importlib.util
import sys
import types

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from tests.conftest import tiny_model_config

from bdtrack.models import build_model
from bdtrack.models.checkpoint import CheckpointError, load_model, read_checkpoint, save_model
from bdtrack.models.pretrained import PretrainedError, load_pretrained_backbone


def _imagenet_state(cfg, grid=4, seed=0):
    """A timm-named ViT state dict as DeiT ships it: cls token, (1, 1 + grid², d) pos_embed, head."""
    torch.manual_seed(seed)
    ref = build_model(cfg).backbone
    for p in ref.parameters():
        torch.nn.init.normal_(p, std=0.1)
    state = {k: v.clone() for k, v in ref.state_dict().items() if not k.startswith("pos_embed_")}
    d = cfg.embed_dim
    state["cls_token"] = torch.randn(1, 1, d)
    state["pos_embed"] = torch.randn(1, 1 + grid * grid, d)
    state["head.weight"] = torch.randn(10, d)
    state["head.bias"] = torch.randn(10)
    return state


def _assert_backbone_equals(net, state):
    own = net.backbone.state_dict()
    for k, v in state.items():
        if k in own:
            assert torch.equal(own[k], v), k


@pytest.mark.parametrize("wrapper", [None, "model", "state_dict"])
def test_timm_pth_with_and_without_wrapper(tmp_path, wrapper):
    cfg = tiny_model_config()
    state = _imagenet_state(cfg)
    path = tmp_path / "deit.pth"
    torch.save(state if wrapper is None else {wrapper: state, "epoch": 300}, path)
    net = build_model(cfg)
    report = load_pretrained_backbone(net, path)
    _assert_backbone_equals(net, state)
    assert report.missing == ["pos_embed_x", "pos_embed_z"]  # zero-initialised, learned in tracking
    assert report.unexpected == []
    assert {"cls_token", "pos_embed", "head.weight", "head.bias"} <= set(report.ignored)
    assert float(net.backbone.pos_embed_x.detach().abs().sum()) == 0.0


def test_safetensors_and_backbone_prefix(tmp_path):
    from safetensors.torch import save_file

    cfg = tiny_model_config()
    state = _imagenet_state(cfg)
    path = tmp_path / "deit.safetensors"
    save_file({f"backbone.{k}": v.contiguous() for k, v in state.items()} | {"extra.thing": torch.zeros(1)}, str(path))
    net = build_model(cfg)
    report = load_pretrained_backbone(net, path)
    _assert_backbone_equals(net, state)
    assert report.unexpected == ["extra.thing"]


def _write_augreg_npz(path, state, depth, d):
    """The big_vision layout of a ViT, written from timm-named tensors (the inverse of our reader)."""
    a = {k: v.numpy() for k, v in state.items()}
    out = {
        "embedding/kernel": a["patch_embed.proj.weight"].transpose(2, 3, 1, 0),
        "embedding/bias": a["patch_embed.proj.bias"],
        "Transformer/encoder_norm/scale": a["norm.weight"],
        "Transformer/encoder_norm/bias": a["norm.bias"],
        "Transformer/posembed_input/pos_embedding": a["pos_embed"],
        "cls": a["cls_token"],
        "head/kernel": a["head.weight"].T,
        "head/bias": a["head.bias"],
    }
    heads = 2
    hd = d // heads
    for i in range(depth):
        p, b = f"Transformer/encoderblock_{i}/", f"blocks.{i}."
        att, mlp = p + "MultiHeadDotProductAttention_1/", p + "MlpBlock_3/"
        out[p + "LayerNorm_0/scale"], out[p + "LayerNorm_0/bias"] = a[b + "norm1.weight"], a[b + "norm1.bias"]
        out[p + "LayerNorm_2/scale"], out[p + "LayerNorm_2/bias"] = a[b + "norm2.weight"], a[b + "norm2.bias"]
        qkv_w = a[b + "attn.qkv.weight"].reshape(3, d, d)
        qkv_b = a[b + "attn.qkv.bias"].reshape(3, d)
        for j, n in enumerate(("query", "key", "value")):
            out[att + f"{n}/kernel"] = qkv_w[j].T.reshape(d, heads, hd)
            out[att + f"{n}/bias"] = qkv_b[j].reshape(heads, hd)
        out[att + "out/kernel"] = a[b + "attn.proj.weight"].T.reshape(heads, hd, d)
        out[att + "out/bias"] = a[b + "attn.proj.bias"]
        out[mlp + "Dense_0/kernel"], out[mlp + "Dense_0/bias"] = a[b + "mlp.fc1.weight"].T, a[b + "mlp.fc1.bias"]
        out[mlp + "Dense_1/kernel"], out[mlp + "Dense_1/bias"] = a[b + "mlp.fc2.weight"].T, a[b + "mlp.fc2.bias"]
    np.savez(path, **out)


def test_augreg_npz(tmp_path):
    cfg = tiny_model_config()
    state = _imagenet_state(cfg)
    path = tmp_path / "augreg.npz"
    _write_augreg_npz(path, state, cfg.depth, cfg.embed_dim)
    net = build_model(cfg)
    report = load_pretrained_backbone(net, path)
    own = net.backbone.state_dict()
    for k, v in state.items():
        if k in own:
            torch.testing.assert_close(own[k], v, rtol=0, atol=0, msg=k)
    assert report.missing == ["pos_embed_x", "pos_embed_z"]


def test_pos_embed_interpolation_option(tmp_path):
    cfg = tiny_model_config(pos_embed_init="interpolate")  # template 2×2 tokens, search 4×4
    state = _imagenet_state(cfg, grid=14)
    path = tmp_path / "deit.pth"
    torch.save({"model": state}, path)
    net = build_model(cfg)
    report = load_pretrained_backbone(net, path)
    assert report.missing == []
    grid = state["pos_embed"][:, 1:].reshape(1, 14, 14, -1).permute(0, 3, 1, 2)
    for name, side in (("pos_embed_z", 2), ("pos_embed_x", 4)):
        expected = F.interpolate(grid, size=(side, side), mode="bicubic", align_corners=False)
        expected = expected.permute(0, 2, 3, 1).reshape(1, side * side, -1)
        torch.testing.assert_close(getattr(net.backbone, name).detach(), expected)


def test_pretrained_errors_name_the_file(tmp_path):
    cfg = tiny_model_config()
    net = build_model(cfg)
    with pytest.raises(PretrainedError, match="do not exist"):
        load_pretrained_backbone(net, tmp_path / "missing.pth")
    bad = tmp_path / "bad.pth"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(PretrainedError, match=r"bad\.pth"):
        load_pretrained_backbone(net, bad)
    wide = _imagenet_state(tiny_model_config(embed_dim=64, num_heads=2))
    torch.save(wide, tmp_path / "wide.pth")
    with pytest.raises(PretrainedError, match=r"patch_embed\.proj\.weight has shape"):
        load_pretrained_backbone(net, tmp_path / "wide.pth")


@pytest.mark.parametrize("name", ["bad.safetensors", "bad.npz"])
def test_unreadable_safetensors_and_npz_name_the_file(tmp_path, name):
    bad = tmp_path / name
    bad.write_bytes(b"not a weights file")
    with pytest.raises(PretrainedError, match=rf"pretrained weights '.*{name}' cannot be read"):
        load_pretrained_backbone(build_model(tiny_model_config()), bad)


@pytest.mark.skipif(importlib.util.find_spec("timm") is None, reason="timm is not installed")
def test_block_outputs_match_timm_deit_tiny():
    import timm

    from bdtrack.models.vit import ViTBackbone

    ref = timm.create_model("deit_tiny_patch16_224", pretrained=False, num_classes=0).eval()
    ours = ViTBackbone(build_model("bdtrack_deit_tiny").cfg).eval()
    state = {k: v for k, v in ref.state_dict().items() if k in ours.state_dict()}
    ours.load_state_dict(state, strict=False)
    tokens = torch.randn(2, 320, 192)
    with torch.no_grad():
        a, b = tokens, tokens
        for blk_ref, blk_ours in zip(ref.blocks, ours.blocks, strict=True):
            a, b = blk_ref(a), blk_ours(b)
            assert (a - b).abs().max().item() < 1e-5
        assert (ref.norm(a) - ours.norm(b)).abs().max().item() < 1e-5
        img = torch.randn(1, 3, 224, 224)
        assert (ref.patch_embed(img) - ours.patch_embed(img)).abs().max().item() < 1e-5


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
    from bdtrack.training.checkpoint import CHECKPOINT_DIR

    run = tmp_path / "run"
    with pytest.raises(CheckpointError, match="does not exist"):
        load_model(run)
    (run / CHECKPOINT_DIR).mkdir(parents=True)
    with pytest.raises(CheckpointError, match=r"is a folder without a readable checkpoint in checkpoints/: pass"):
        load_model(run)
    from bdtrack.training.checkpoint import capture_rng, checkpoint_name, save_training_checkpoint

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
