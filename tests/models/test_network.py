import dataclasses

import pytest
import torch
from tests.conftest import tiny_model_config

from bdtrack.models import build_model
from bdtrack.models.bdtrack import BDTrackNet


def _inputs(cfg, b=1):
    return torch.randn(b, 3, cfg.template_size, cfg.template_size), torch.randn(b, 3, cfg.search_size, cfg.search_size)


def _count_blocks(net: BDTrackNet) -> list[int]:
    calls = []
    for i, blk in enumerate(net.backbone.blocks):
        blk.register_forward_hook(lambda m, inp, out, i=i: calls.append(i))
    return calls


def _set_gate_scores(net: BDTrackNet, score: float) -> None:
    """Makes every gate output ``score`` whatever the tokens (zero weights, logit bias)."""
    logit = torch.logit(torch.tensor(score)).item()
    for gate in net.exit_gates.values():
        torch.nn.init.zeros_(gate.fc.weight)
        torch.nn.init.constant_(gate.fc.bias, logit)


def test_default_network_shapes_and_dtypes():
    net = build_model("bdtrack_deit_tiny").eval()
    z, x = _inputs(net.cfg, 2)
    with torch.no_grad():
        out = net(z, x, policy="full")
    assert out["tokens"].shape == (2, 320, 192) and out["tokens"].dtype == torch.float32
    assert out["template_tokens"].shape == (2, 64, 192)
    assert out["score_map"].shape == (2, 1, 16, 16)
    assert out["size_map"].shape == (2, 2, 16, 16)
    assert out["offset_map"].shape == (2, 2, 16, 16)
    assert out["pred_boxes"].shape == (2, 4)
    assert out["exit_scores"].shape == (2, 5) and out["exit_mask"].all()
    assert out["exit_layer"].tolist() == [12, 12] and out["exit_layer"].dtype == torch.int64
    assert float(out["score_map"].min()) >= 1e-4 and float(out["score_map"].max()) <= 1 - 1e-4
    # timm names under backbone., OSTrack names under box_head.
    keys = set(net.state_dict())
    for k in (
        "backbone.patch_embed.proj.weight",
        "backbone.blocks.11.attn.qkv.weight",
        "backbone.blocks.0.mlp.fc2.bias",
        "backbone.norm.weight",
        "backbone.pos_embed_z",
        "backbone.pos_embed_x",
        "box_head.conv1_ctr.0.weight",
        "box_head.conv5_size.weight",
        "exit_gates.7.fc.weight",
    ):
        assert k in keys
    assert "exit_gates.6.fc.weight" not in keys  # n_enf = 7: blocks 0..6 always run
    assert float(net.backbone.pos_embed_z.detach().abs().sum()) == 0.0  # zero-initialised


def test_stages_compose_to_the_forward(tiny_cfg):
    net = build_model(tiny_cfg).eval()
    z, x = _inputs(tiny_cfg)
    with torch.no_grad():
        out = net(z, x, policy="full")
        t = net.stem(z, x)
        for b in range(tiny_cfg.n_enf, tiny_cfg.depth):
            net.exit_score(b, t)
            t = net.run_block(b, t)
        maps = net.head(t)
    torch.testing.assert_close(t, out["tokens"], rtol=0, atol=0)
    torch.testing.assert_close(maps["score_map"], out["score_map"], rtol=0, atol=0)


def test_dynamic_with_unreachable_threshold_equals_full(tiny_cfg):
    net = build_model(dataclasses.replace(tiny_cfg, exit_eps=-100.0)).eval()
    _set_gate_scores(net, 0.999)
    z, x = _inputs(tiny_cfg, 3)
    with torch.no_grad():
        dyn = net(z, x, policy="dynamic")
        full = net(z, x, policy="full")
    for key in ("tokens", "score_map", "size_map", "offset_map", "pred_boxes", "exit_scores"):
        assert torch.equal(dyn[key], full[key]), key
    assert dyn["exit_layer"].tolist() == [tiny_cfg.depth] * 3


@pytest.mark.parametrize("k", [1, 2, 4, 6])
def test_fixed_k_runs_exactly_k_blocks(tiny_cfg, k):
    net = build_model(tiny_cfg).eval()
    calls = _count_blocks(net)
    z, x = _inputs(tiny_cfg)
    with torch.no_grad():
        out = net(z, x, policy=f"fixed:{k}")
    assert calls == list(range(k))
    assert out["exit_layer"].tolist() == [k]


@pytest.mark.parametrize(("score", "expected_blocks"), [(0.96, 2), (0.5, 3), (0.3, 5), (0.1, 6)])
def test_cumulative_exit_rule_by_hand(tiny_cfg, score, expected_blocks):
    # n_enf 2, gates before blocks 2..5, λ 1, threshold 0.95: q after g gates = g·score.
    # 0.96: the first gate exits → 2 blocks. 0.5: q = 1.0 at the second gate → 3 blocks.
    # 0.3: 0.9 < 0.95 after three gates, 1.2 at the fourth → 5 blocks. 0.1: never → all 6.
    net = build_model(tiny_cfg).eval()
    _set_gate_scores(net, score)
    calls = _count_blocks(net)
    z, x = _inputs(tiny_cfg)
    with torch.no_grad():
        out = net(z, x, policy="dynamic")
    assert out["exit_layer"].tolist() == [expected_blocks]
    assert calls == list(range(expected_blocks))  # skipped blocks are not computed at batch 1
    examined = min(expected_blocks - tiny_cfg.n_enf + 1, tiny_cfg.depth - tiny_cfg.n_enf)
    assert out["exit_mask"].sum().item() == examined
    torch.testing.assert_close(out["exit_scores"][0, :examined], torch.full((examined,), score))


def test_exit_lambda_scales_the_cumulative_score(tiny_cfg):
    net = build_model(dataclasses.replace(tiny_cfg, exit_lambda=2.0)).eval()
    _set_gate_scores(net, 0.3)  # q = 0.6, 1.2 → exits at the second gate: 3 blocks
    with torch.no_grad():
        out = net(*_inputs(tiny_cfg), policy="dynamic")
    assert out["exit_layer"].tolist() == [3]


def test_per_sample_exits_in_a_batch_equal_running_alone(tiny_cfg):
    net = build_model(tiny_cfg).eval()
    # Gate weights on the first channel make exits depend on the input.
    for gate in net.exit_gates.values():
        torch.nn.init.normal_(gate.fc.weight, std=2.0)
        torch.nn.init.constant_(gate.fc.bias, -0.5)
    z, x = _inputs(tiny_cfg, 8)
    z = z * torch.linspace(0.2, 3.0, 8).view(8, 1, 1, 1)
    with torch.no_grad():
        batch = net(z, x, policy="dynamic")
        alone = [net(z[i : i + 1], x[i : i + 1], policy="dynamic") for i in range(8)]
    layers = batch["exit_layer"].tolist()
    assert layers == [a["exit_layer"].item() for a in alone]
    assert len(set(layers)) > 1, f"test needs varied exits, got {layers}"
    for i, a in enumerate(alone):
        for key in ("tokens", "score_map", "pred_boxes", "exit_scores"):
            torch.testing.assert_close(batch[key][i : i + 1], a[key], rtol=1e-5, atol=1e-5)
        assert torch.equal(batch["exit_mask"][i : i + 1], a["exit_mask"])


def test_exec_blocks_forces_per_sample_depth(tiny_cfg):
    net = build_model(tiny_cfg).eval()
    z, x = _inputs(tiny_cfg, 3)
    with torch.no_grad():
        out = net.forward_tokens(z, x, exec_blocks=torch.tensor([2, 4, 6]))
        ref = [net.forward_tokens(z[i : i + 1], x[i : i + 1], policy=f"fixed:{k}") for i, k in enumerate([2, 4, 6])]
    assert out["exit_layer"].tolist() == [2, 4, 6]
    for i in range(3):
        torch.testing.assert_close(out["tokens"][i : i + 1], ref[i]["tokens"], rtol=1e-5, atol=1e-5)


def test_training_forward_backpropagates_through_exits(tiny_cfg):
    net = build_model(tiny_cfg).train()
    _set_gate_scores(net, 0.5)
    z, x = _inputs(tiny_cfg, 4)
    out = net(z, x)
    (out["score_map"].sum() + out["exit_scores"].sum()).backward()
    assert net.exit_gates["2"].fc.bias.grad is not None
    assert net.backbone.blocks[0].attn.qkv.weight.grad is not None
    assert net.backbone.blocks[5].attn.qkv.weight.grad is None  # exited at 3 blocks: never ran


def test_no_deem_means_full_depth(tiny_cfg):
    net = build_model(dataclasses.replace(tiny_cfg, deem=False)).eval()
    assert net.exit_gates is None
    with torch.no_grad():
        out = net(*_inputs(tiny_cfg), policy="dynamic")
    assert out["exit_layer"].tolist() == [tiny_cfg.depth] and out["exit_scores"].shape == (1, 0)


def test_attention_paths_against_hand_computation():
    from bdtrack.models.vit import Attention

    torch.manual_seed(1)
    x = torch.randn(2, 5, 8)
    std, quirk = Attention(8, 2), Attention(8, 2, quirk=True)
    quirk.load_state_dict(std.state_dict())
    q, k, v = std.qkv(x).reshape(2, 5, 3, 2, 4).permute(2, 0, 3, 1, 4)
    a = torch.softmax(q @ k.transpose(-2, -1) / 2.0, dim=-1)  # head_dim 4 → scale 1/2
    for attn, module in ((a, std), (a + 0.1 * a**2, quirk)):
        expected = module.proj((attn @ v).transpose(1, 2).reshape(2, 5, 8))
        torch.testing.assert_close(module(x), expected, rtol=1e-5, atol=1e-6)


def test_bad_policy_and_config_are_named():
    from bdtrack.config import ConfigError, ModelConfig

    net = build_model(tiny_model_config()).eval()
    with pytest.raises(ConfigError, match="fixed:0"):
        net(*_inputs(net.cfg), policy="fixed:0")
    with pytest.raises(ConfigError, match="n_enf=13"):
        ModelConfig(n_enf=13)
    with pytest.raises(ConfigError, match="search_size=250"):
        ModelConfig(search_size=250)
