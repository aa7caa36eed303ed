"""Our backbone against a tiny ViT made by the real timm (``tests/fixtures/make_timm_fixture.py``).

The weights and the expected outputs were written by timm 1.0.31; they load here through
``load_pretrained_backbone``, the path that ImageNet DeiT/ViT files take.
"""

from pathlib import Path

import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file
from tests.conftest import tiny_model_config

from bdtrack.models import build_model
from bdtrack.models.pretrained import PretrainedError, load_pretrained_backbone, read_pretrained

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "timm_vit"
# The timm model: 16 px images, 4 px patches (a 4×4 grid), width 32, 2 heads, 2 blocks, 3 classes.
TOL = dict(rtol=1e-5, atol=1e-5)


def _cfg(**overrides):
    base = dict(
        embed_dim=32, depth=2, num_heads=2, patch_size=4, template_size=8, search_size=16, n_enf=1, head_channels=8
    )
    return tiny_model_config(**(base | {"pos_embed_init": "interpolate"} | overrides))


@pytest.fixture(scope="module")
def timm_outputs():
    return load_file(str(FIXTURE / "outputs.safetensors"))


@pytest.fixture(scope="module")
def timm_weights():
    return load_file(str(FIXTURE / "weights.safetensors"))


def test_fixture_says_what_made_it():
    with safe_open(str(FIXTURE / "outputs.safetensors"), "pt") as f:
        meta = f.metadata()
    assert meta["timm"] == "1.0.31" and meta["model"] == "vit_tiny_patch16_224"


@pytest.mark.parametrize("name", ["weights.safetensors", "augreg.npz"])
def test_backbone_reproduces_timm(name, timm_outputs):
    """Patch embedding, position embeddings, each block and the final norm give timm's recorded values."""
    out = timm_outputs
    net = build_model(_cfg()).eval()
    report = load_pretrained_backbone(net, FIXTURE / name)
    assert report.missing == [] and report.unexpected == []
    head = ["head.bias", "head.weight"] if name.endswith(".safetensors") else []  # our .npz reader skips the head
    assert sorted(report.ignored) == ["cls_token", *head, "pos_embed"]
    bb = net.backbone
    with torch.no_grad():
        torch.testing.assert_close(bb.patch_embed(out["image"]), out["patch_tokens"], **TOL)
        tokens = bb.embed(out["template"], out["image"])
        torch.testing.assert_close(tokens[:, :4], out["template_tokens"], **TOL)  # 2×2 template grid
        torch.testing.assert_close(tokens[:, 4:], out["block_input"][:, 1:], **TOL)  # timm's, less its cls token
        t = out["block_input"]  # with timm's cls token: our blocks take any sequence of tokens
        for i, block in enumerate(bb.blocks):
            t = block(t)
            torch.testing.assert_close(t, out[f"block_{i}"], **TOL, msg=f"block {i}")
        torch.testing.assert_close(bb.norm(t), out["features"], **TOL)


def test_outputs_differ_from_a_fresh_backbone(timm_outputs):
    """The comparison above can fail: an unloaded backbone is far from timm's features."""
    out = timm_outputs
    bb = build_model(_cfg()).eval().backbone
    with torch.no_grad():
        t = out["block_input"]
        for block in bb.blocks:
            t = block(t)
        assert (bb.norm(t) - out["features"]).abs().max() > 0.5


def test_position_grid_resampled_as_timm_does(timm_outputs):
    """A 4×4 pretrained grid, shrunk to a 2×2 template grid and grown to an 8×8 search grid."""
    net = build_model(_cfg(search_size=32))
    load_pretrained_backbone(net, FIXTURE / "weights.safetensors")
    torch.testing.assert_close(net.backbone.pos_embed_z.detach(), timm_outputs["pos_embed_2x2"], **TOL)
    torch.testing.assert_close(net.backbone.pos_embed_x.detach(), timm_outputs["pos_embed_8x8"], **TOL)


def test_pos_embed_zero_option_leaves_the_grids_at_zero(timm_weights):
    net = build_model(_cfg(pos_embed_init="zero"))
    report = load_pretrained_backbone(net, FIXTURE / "weights.safetensors")
    assert report.missing == ["pos_embed_x", "pos_embed_z"]  # learned in tracking
    assert float(net.backbone.pos_embed_x.detach().abs().sum()) == 0.0
    torch.testing.assert_close(net.backbone.blocks[1].mlp.fc2.weight.detach(), timm_weights["blocks.1.mlp.fc2.weight"])


def test_augreg_npz_reads_as_timm_reads_it(timm_weights):
    """The fixture script checked with timm's own .npz reader that the npz holds these tensors."""
    ours = read_pretrained(FIXTURE / "augreg.npz")
    assert set(ours) == set(timm_weights) - {"head.weight", "head.bias"}  # the classifier is not read
    for k, v in ours.items():
        torch.testing.assert_close(v, timm_weights[k], rtol=0, atol=0, msg=k)


# ---------------------------------------------------------------- the ways such files come


def _assert_backbone_holds(net, state):
    own = net.backbone.state_dict()
    loaded = [k for k in state if k in own]
    assert len(loaded) == len(own) - 2  # all but the two position grids
    for k in loaded:
        assert torch.equal(own[k], state[k]), k


@pytest.mark.parametrize("wrapper", [None, "model", "state_dict"])
def test_timm_pth_with_and_without_wrapper(tmp_path, wrapper, timm_weights):
    path = tmp_path / "deit.pth"
    torch.save(timm_weights if wrapper is None else {wrapper: timm_weights, "epoch": 300}, path)
    net = build_model(_cfg(pos_embed_init="zero"))
    report = load_pretrained_backbone(net, path)
    _assert_backbone_holds(net, timm_weights)
    assert report.missing == ["pos_embed_x", "pos_embed_z"] and report.unexpected == []


def test_safetensors_and_backbone_prefix(tmp_path, timm_weights):
    from safetensors.torch import save_file

    path = tmp_path / "deit.safetensors"
    save_file({f"backbone.{k}": v for k, v in timm_weights.items()} | {"extra.thing": torch.zeros(1)}, str(path))
    net = build_model(_cfg())
    report = load_pretrained_backbone(net, path)
    _assert_backbone_holds(net, timm_weights)
    assert report.unexpected == ["extra.thing"]


def test_pretrained_errors_name_the_file(tmp_path):
    net = build_model(tiny_model_config())  # width 32 as the fixture, but 16 px patches
    with pytest.raises(PretrainedError, match="do not exist"):
        load_pretrained_backbone(net, tmp_path / "missing.pth")
    bad = tmp_path / "bad.pth"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(PretrainedError, match=r"bad\.pth"):
        load_pretrained_backbone(net, bad)
    with pytest.raises(
        PretrainedError,
        match=r"weights\.safetensors'?: patch_embed\.proj\.weight has shape \(32, 3, 4, 4\), "
        r"the backbone expects \(32, 3, 16, 16\)",
    ):
        load_pretrained_backbone(net, FIXTURE / "weights.safetensors")


@pytest.mark.parametrize("name", ["bad.safetensors", "bad.npz"])
def test_unreadable_safetensors_and_npz_name_the_file(tmp_path, name):
    bad = tmp_path / name
    bad.write_bytes(b"not a weights file")
    with pytest.raises(PretrainedError, match=rf"pretrained weights '.*{name}' cannot be read"):
        load_pretrained_backbone(build_model(tiny_model_config()), bad)
