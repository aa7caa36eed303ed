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
        t = net.tokens_by_depth(z, x, last=tiny_cfg.n_enf)[-1]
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


# ---------------------------------------------------------------- deep supervision (training forward)
def test_forward_deep_heads_equal_the_fixed_depth_forwards(tiny_cfg):
    net = build_model(tiny_cfg).eval()
    for gate in net.exit_gates.values():
        torch.nn.init.normal_(gate.fc.weight, std=2.0)
    z, x = _inputs(tiny_cfg, 3)
    z = z * torch.tensor([0.2, 1.0, 3.0]).view(3, 1, 1, 1)
    with torch.no_grad():
        deep = net.forward_deep(z, x, heads=[2, 4, 6])
        dyn = net(z, x, policy="dynamic")
        for k in (2, 4, 6):
            ref = net(z, x, policy=f"fixed:{k}")
            for key in ("score_map", "size_map", "offset_map", "pred_boxes", "score"):
                torch.testing.assert_close(deep["depth_outputs"][k][key], ref[key], rtol=1e-5, atol=1e-6)
            torch.testing.assert_close(deep["depth_tokens"][k], ref["tokens"], rtol=1e-5, atol=1e-6)
    assert sorted(deep["depth_outputs"]) == [2, 4, 6] and len(deep["depth_tokens"]) == 7
    # Every gate is evaluated; the rule's depth and examined gates are those of the dynamic forward.
    assert deep["exit_scores"].shape == (3, 4)
    assert deep["exit_layer"].tolist() == dyn["exit_layer"].tolist()
    assert torch.equal(deep["exit_mask"], dyn["exit_mask"])
    torch.testing.assert_close(deep["exit_scores"][dyn["exit_mask"]], dyn["exit_scores"][dyn["exit_mask"]])


def test_forward_deep_detached_gates_leave_the_features_alone(tiny_cfg):
    net = build_model(tiny_cfg).train()
    z, x = _inputs(tiny_cfg, 2)
    qkv = [blk.attn.qkv.weight for blk in net.backbone.blocks]
    for gate_grad, reaches in ((False, False), (True, True)):
        out = net.forward_deep(z, x, heads=[6], gate_grad=gate_grad)
        grads = torch.autograd.grad(out["exit_scores"].sum(), qkv, allow_unused=True)
        assert any(g is not None for g in grads) == reaches
    with pytest.raises(ValueError, match=r"\[7\] lie outside \[1, depth=6\]"):
        net.forward_deep(z, x, heads=[7])


# ---------------------------------------------------------------- patience and confidence policies
def _identity_from(net: BDTrackNet, first: int) -> None:
    """Blocks ``first``… add nothing (zero output projections): the tokens stop changing there."""
    for blk in net.backbone.blocks[first:]:
        for lin in (blk.attn.proj, blk.mlp.fc2):
            torch.nn.init.zeros_(lin.weight)
            torch.nn.init.zeros_(lin.bias)


def _cells_and_peaks(net: BDTrackNet, z, x) -> tuple[dict[int, int], dict[int, float]]:
    cells, peaks = {}, {}
    for k in range(net.cfg.n_enf, net.cfg.depth + 1):
        s = net(z, x, policy=f"fixed:{k}")["score_map"].flatten()
        cells[k], peaks[k] = int(s.argmax()), float(s.max())
    return cells, peaks


@pytest.mark.parametrize(("t", "blocks", "heads"), [(1, 4, 3), (2, 5, 4), (3, 6, 5)])
def test_patience_exits_when_the_argmax_cell_stops_changing(tiny_cfg, t, blocks, heads):
    # Blocks 3.. are identities and block 2 is amplified, so the argmax cell of depths 3, 4, 5, 6 is the same
    # and differs at 2 (checked). Checks run at depths 2..5: patience t exits at depth 3 + t (3 + t − 1
    # checks); past depth 5 the sample runs all 6 blocks and the head once more.
    net = build_model(tiny_cfg).eval()
    _identity_from(net, 3)
    with torch.no_grad():
        net.backbone.blocks[2].mlp.fc2.weight.mul_(50.0)
    z, x = _inputs(tiny_cfg)
    calls = _count_blocks(net)
    with torch.no_grad():
        cells, _ = _cells_and_peaks(net, z, x)
        assert cells[2] != cells[3] == cells[4] == cells[5] == cells[6], cells
        calls.clear()
        out = net(z, x, policy=f"patience:{t}")
        assert calls == list(range(blocks))  # blocks after the exit are not computed
        ref = net(z, x, policy=f"fixed:{blocks}")
    assert out["exit_layer"].tolist() == [blocks] and out["head_calls"].tolist() == [heads]
    for key in ("score_map", "size_map", "offset_map", "pred_boxes"):
        torch.testing.assert_close(out[key], ref[key], rtol=0, atol=0)


def test_confidence_exits_at_the_first_depth_whose_peak_passes(tiny_cfg):
    net = build_model(tiny_cfg).eval()
    z, x = _inputs(tiny_cfg)
    with torch.no_grad():
        _, peaks = _cells_and_peaks(net, z, x)
        # The highest peak among the checked depths 2..5, at its first depth j: every earlier peak is lower.
        j = max(range(2, 6), key=lambda k: (peaks[k], -k))
        assert j > 2, peaks  # the case needs a later exit than the first check
        out = net(z, x, policy=f"confidence:{peaks[j]}")
        never = net(z, x, policy="confidence:1.0")
        full = net(z, x, policy="full")
    assert out["exit_layer"].tolist() == [j] and out["head_calls"].tolist() == [j - 1]
    torch.testing.assert_close(out["score_map"], net(z, x, policy=f"fixed:{j}")["score_map"], rtol=0, atol=0)
    assert never["exit_layer"].tolist() == [6] and never["head_calls"].tolist() == [5]
    torch.testing.assert_close(never["score_map"], full["score_map"], rtol=0, atol=0)
    assert full["head_calls"].tolist() == [1]


@pytest.mark.parametrize("kind", ["patience", "confidence"])
def test_head_policies_in_a_batch_equal_running_alone(tiny_cfg, kind):
    net = build_model(tiny_cfg).eval()
    _identity_from(net, 4)
    with torch.no_grad():
        for blk in net.backbone.blocks[2:4]:
            blk.mlp.fc2.weight.mul_(50.0)
    z, x = _inputs(tiny_cfg, 6)
    x = x * torch.linspace(0.2, 3.0, 6).view(6, 1, 1, 1)
    with torch.no_grad():
        # confidence: the median peak at the first check, so that some samples exit there and some later.
        policy = "patience:1" if kind == "patience" else f"confidence:{float(net(z, x, 'fixed:2')['score'].median())}"
        batch = net(z, x, policy=policy)
        alone = [net(z[i : i + 1], x[i : i + 1], policy=policy) for i in range(6)]
    assert batch["exit_layer"].tolist() == [a["exit_layer"].item() for a in alone]
    assert len(set(batch["exit_layer"].tolist())) > 1, batch["exit_layer"]
    assert batch["head_calls"].tolist() == [a["head_calls"].item() for a in alone]
    for i, a in enumerate(alone):
        torch.testing.assert_close(batch["score_map"][i : i + 1], a["score_map"], rtol=1e-5, atol=1e-6)


def test_exit_policy_parser():
    from bdtrack.config import ConfigError, parse_exit_policy

    assert parse_exit_policy("patience:2") == ("patience", 2)
    assert parse_exit_policy("confidence:0.6") == ("confidence", 0.6)
    assert parse_exit_policy("fixed:9") == ("fixed", 9)
    for bad in ("patience:0", "confidence:1.5", "confidence:x", "pabee:2"):
        with pytest.raises(ConfigError, match=r"patience:t \(t ≥ 1\), confidence:s"):
            parse_exit_policy(bad)
