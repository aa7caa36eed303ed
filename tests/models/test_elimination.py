"""Candidate elimination (model.ce_blocks, OSTrack-CE): which tokens stay, what the dropped ones keep, and
that every path through the network (exits, batches, deep supervision) sees the same tokens."""

import math

import pytest
import torch
import torch.nn.functional as F
from tests.conftest import tiny_model_config

from bdtrack.config import ConfigError, ModelConfig
from bdtrack.models import build_model


def _net(**overrides):
    torch.manual_seed(0)
    cfg = tiny_model_config(template_size=64, search_size=128, **overrides)  # 4×4 template, 8×8 search tokens
    return build_model(cfg).eval()


def _crops(b=1):
    return torch.randn(b, 3, 64, 64), torch.randn(b, 3, 128, 128)


def test_counts_follow_the_keep_ratio():
    cfg = ModelConfig(ce_blocks=(4, 7, 10), ce_keep_ratio=0.7)
    # 256 search tokens; ceil(0.7 * 256) = 180, ceil(0.7 * 180) = 126, ceil(0.7 * 126) = 89
    assert [cfg.search_tokens_after(k) for k in (0, 3, 4, 6, 7, 9, 10, 12)] == [256, 256, 180, 180, 126, 126, 89, 89]
    assert ModelConfig().search_tokens_after(12) == 256


@pytest.mark.parametrize(
    "changes, key",
    [
        ({"ce_blocks": (0,)}, "model.ce_blocks"),
        ({"ce_blocks": (13,)}, "model.ce_blocks"),
        ({"ce_blocks": (4, 4)}, "model.ce_blocks"),
        ({"ce_keep_ratio": 0.0}, "model.ce_keep_ratio"),
        ({"ce_keep_ratio": 1.5}, "model.ce_keep_ratio"),
    ],
)
def test_bad_settings_are_refused_by_name(changes, key):
    with pytest.raises(ConfigError, match=key):
        ModelConfig(**changes)


def test_ratio_one_is_the_plain_network():
    plain, ce = _net(), _net(ce_blocks=(2, 4), ce_keep_ratio=1.0)
    z, x = _crops(2)
    with torch.no_grad():
        a, b = plain(z, x, policy="full"), ce(z, x, policy="full")
    torch.testing.assert_close(a["tokens"], b["tokens"])
    torch.testing.assert_close(a["score_map"], b["score_map"])


def _block_by_hand(blk, x):
    """A pre-norm block written out from its weights: (tokens after attention, attention weights, output)."""
    b, n, d = x.shape
    h = blk.attn.num_heads
    y = F.layer_norm(x, (d,), blk.norm1.weight, blk.norm1.bias, blk.norm1.eps)
    q, k, v = F.linear(y, blk.attn.qkv.weight, blk.attn.qkv.bias).reshape(b, n, 3, h, d // h).permute(2, 0, 3, 1, 4)
    w = (q @ k.transpose(-2, -1) / math.sqrt(d // h)).softmax(-1)
    mid = x + F.linear((w @ v).transpose(1, 2).reshape(b, n, d), blk.attn.proj.weight, blk.attn.proj.bias)
    y = F.layer_norm(mid, (d,), blk.norm2.weight, blk.norm2.bias, blk.norm2.eps)
    hidden = F.gelu(F.linear(y, blk.mlp.fc1.weight, blk.mlp.fc1.bias))
    out = mid + F.linear(hidden, blk.mlp.fc2.weight, blk.mlp.fc2.bias)
    return mid, w, out


def test_the_search_tokens_the_template_centre_attends_to_most_stay():
    net = _net(ce_blocks=(2, 3), ce_keep_ratio=0.5)
    z, x = _crops()
    kz, centre = 16, [5, 6, 9, 10]  # the middle 2×2 of the 4×4 template grid
    with torch.no_grad():
        t = net.run_block(0, net.backbone.embed(z, x))
        got, keep = net.step(1, t, None)
        mid, w, out = _block_by_hand(net.backbone.blocks[1], t)
        score = w[0][:, centre, kz:].mean(dim=(0, 1))  # over heads and centre queries
        want_keep = sorted(score.argsort(descending=True)[:32].tolist())  # ceil(0.5 * 64)
        assert keep[0].tolist() == want_keep
        dropped = [i for i in range(64) if i not in want_keep]
        torch.testing.assert_close(got[0, [kz + i for i in dropped]], mid[0, [kz + i for i in dropped]])
        torch.testing.assert_close(got[0, [kz + i for i in want_keep]], out[0, [kz + i for i in want_keep]])
        torch.testing.assert_close(got[0, :kz], out[0, :kz])

        # The next block: the running tokens attend only to each other; the dropped ones stay as they are.
        got2, keep2 = net.step(2, got, keep)
        assert keep2.shape == (1, 16) and set(keep2[0].tolist()) <= set(want_keep)
        rows = list(range(kz)) + [kz + i for i in want_keep]
        mid2, w2, out2 = _block_by_hand(net.backbone.blocks[2], got[:, rows])
        score2 = w2[0][:, centre, kz:].mean(dim=(0, 1))
        order = score2.argsort(descending=True).tolist()
        assert keep2[0].tolist() == sorted(want_keep[i] for i in order[:16])
        torch.testing.assert_close(got2[0, [kz + i for i in dropped]], got[0, [kz + i for i in dropped]])
        now_dropped = order[16:]  # dropped in this block: they keep the tokens after its attention
        for picked, want in ((now_dropped, mid2), (order[:16], out2)):
            torch.testing.assert_close(got2[0, [kz + want_keep[i] for i in picked]], want[0, [kz + i for i in picked]])


def test_exits_and_batches_see_the_tokens_of_a_single_run():
    net = _net(ce_blocks=(2, 4), ce_keep_ratio=0.6)
    z, x = _crops(3)
    with torch.no_grad():
        by_depth = net.tokens_by_depth(z, x)
        batch = net(z, x, exec_blocks=torch.tensor([3, 6, 4]))
        for i, k in enumerate([3, 6, 4]):
            single = net(z[i : i + 1], x[i : i + 1], policy=f"fixed:{k}")
            torch.testing.assert_close(batch["tokens"][i], by_depth[k][i], atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(single["tokens"][0], by_depth[k][i], atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(single["score_map"][0], batch["score_map"][i], atol=1e-5, rtol=1e-5)


def test_deep_supervision_trains_every_block_through_the_elimination():
    net = _net(ce_blocks=(2, 4), ce_keep_ratio=0.6).train()
    z, x = _crops(2)
    out = net.forward_deep(z, x, heads=[3, 6])
    with torch.no_grad():  # the training forward sees what inference at that depth sees
        for k in (3, 6):
            inference = net(z, x, policy=f"fixed:{k}")["score_map"]
            torch.testing.assert_close(out["depth_outputs"][k]["score_map"], inference, atol=1e-5, rtol=1e-5)
    loss = sum(o["score_map"].square().mean() for o in out["depth_outputs"].values()) + out["exit_scores"].sum()
    loss.backward()
    for blk in net.backbone.blocks:
        assert blk.mlp.fc2.weight.grad is not None and blk.mlp.fc2.weight.grad.abs().sum() > 0
