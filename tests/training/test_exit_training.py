"""Training the exits on what the deeper blocks buy: deep supervision, the oracle exit loss, the depth budget
and where L_br applies (issue 14; docs/method.md, "Training the exit gates")."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import pytest
import torch
from tests.training.train_helpers import make_batch, tiny_model, tiny_run

from bdtrack.config import ConfigError, apply_overrides, from_dict, to_dict
from bdtrack.models import build_model
from bdtrack.models.exits import oracle_targets, rule_depths, soft_depth
from bdtrack.training.actor import BDTrackActor, TrainingModel
from bdtrack.training.config import RunConfig, TrainConfig, load_run_config
from bdtrack.training.losses import (
    blur_robust_loss,
    box_cxcywh_to_xyxy,
    box_xywh_to_xyxy,
    focal_loss,
    gaussian_heatmap,
    giou_loss,
    l1_loss,
    oracle_exit_loss,
    sparsity_loss,
)
from bdtrack.training.runner import train_run


def _shift_blur(images: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    return (images + images.roll(1, dims=-1) + images.roll(-1, dims=-1)) / 3


def _task(out: dict[str, torch.Tensor], gt: torch.Tensor, feat: int) -> tuple[torch.Tensor, ...]:
    cls = focal_loss(out["score_map"].clamp(1e-4, 1 - 1e-4), gaussian_heatmap(gt, feat))
    pred, target = box_cxcywh_to_xyxy(out["pred_boxes"]), box_xywh_to_xyxy(gt).clamp(0, 1)
    giou, iou = giou_loss(pred, target)
    return cls, giou, l1_loss(pred, target), iou


# ---------------------------------------------------------------- the pieces, by hand
def test_rule_depths_by_hand() -> None:
    # n_enf 7, gates before blocks 7..11, λ 1, threshold 0.95.
    scores = torch.tensor(
        [
            [0.96, 0.0, 0.0, 0.0, 0.0],  # exits at the first gate: 7 blocks
            [0.5, 0.5, 0.0, 0.0, 0.0],  # q = 1.0 at the second gate: 8 blocks
            [0.3, 0.3, 0.3, 0.0, 0.1],  # 0.9 until the fifth gate, 1.0 there: 11 blocks
            [0.1, 0.1, 0.1, 0.1, 0.1],  # never: all 12
        ]
    )
    layer, examined = rule_depths(scores, 7, 12, 1.0, 0.95)
    assert layer.tolist() == [7, 8, 11, 12]
    assert examined.sum(dim=1).tolist() == [1, 2, 5, 5]
    layer, _ = rule_depths(scores, 7, 12, 2.0, 0.95)  # λ 2: q doubles
    assert layer.tolist() == [7, 7, 8, 11]


def test_soft_depth_by_hand() -> None:
    # q = 0.5, 1.0 against 0.95 at T = 0.05: 2 + sigmoid(9) + sigmoid(−1).
    d = soft_depth(torch.tensor([[0.5, 0.5]]), 2, 1.0, 0.95, temperature=0.05)
    assert d.item() == pytest.approx(2 + 1 / (1 + math.exp(-9)) + 1 / (1 + math.exp(1)), rel=1e-6)
    # A small temperature gives the rule's depth.
    scores = torch.rand(16, 5, generator=torch.Generator().manual_seed(0)) * 0.6
    hard, _ = rule_depths(scores, 7, 12, 1.0, 0.95)
    torch.testing.assert_close(soft_depth(scores, 7, 1.0, 0.95, temperature=1e-4), hard.float(), rtol=0, atol=1e-3)


def test_oracle_targets_and_loss_by_hand() -> None:
    ious = {2: torch.tensor([0.50, 0.80]), 4: torch.tensor([0.60, 0.70])}
    targets = oracle_targets(ious, range(2, 4), 4, delta=0.05)
    # Gate 2: 0.50 ≥ 0.55? no; 0.80 ≥ 0.65 yes. Gate 3 has no head: 0.
    assert targets.tolist() == [[0.0, 0.0], [1.0, 0.0]]
    assert oracle_targets(ious, range(2, 4), 4, delta=0.1).tolist() == [[1.0, 0.0], [1.0, 0.0]]
    e = torch.tensor([[0.9, 0.2], [0.3, 0.6]])
    expect = -(math.log(0.1) + math.log(0.8) + math.log(0.3) + math.log(0.4)) / 4
    assert oracle_exit_loss(e, targets).item() == pytest.approx(expect, rel=1e-6)
    with pytest.raises(ValueError, match=r"full depth 4; have depths \[2\]"):
        oracle_targets({2: ious[2]}, range(2, 4), 4, 0.05)


# ---------------------------------------------------------------- the actor
def test_deep_supervision_and_oracle_loss_by_hand() -> None:
    mcfg = tiny_model()  # depth 4, n_enf 2: gates before blocks 2 and 3
    tcfg = TrainConfig(mbrv=False, deep_supervision={2: 1.0, 3: 0.0, 4: 3.0}, exit_loss="oracle", exit_delta=0.05)
    net = build_model(mcfg)
    actor = BDTrackActor(tcfg, mcfg)
    batch = make_batch(4)
    inputs = actor.prepare(batch, torch.device("cpu"))
    out = actor.forward(TrainingModel(net), inputs)
    assert sorted(out["depth_outputs"]) == [2, 4]  # weight 0: no head at depth 3
    loss, stats = actor.compute_losses(batch, out)

    gt = batch["search_box"]
    ref = {k: _task(net(inputs["template"], inputs["search"], policy=f"fixed:{k}"), gt, mcfg.feat_size) for k in (2, 4)}
    cls, giou, l1 = ((ref[2][i] + 3 * ref[4][i]) / 4 for i in range(3))
    iou2, iou4 = ref[2][3], ref[4][3]
    e = out["exit_scores"].detach()
    target2 = (iou2 >= iou4 - 0.05).float()
    bce = -(target2 * e[:, 0].log() + (1 - target2) * (1 - e[:, 0]).log()) - (1 - e[:, 1]).log()  # gate 3: target 0
    expect = cls + 2 * giou + 5 * l1 + bce.sum() / 8
    assert loss.item() == pytest.approx(expect.item(), rel=1e-5)
    assert stats["loss_cls"].item() == pytest.approx(cls.item(), rel=1e-5)
    assert stats["iou_at_2"].item() == pytest.approx(iou2.mean().item(), rel=1e-5)
    assert stats["iou"].item() == pytest.approx(iou4.mean().item(), rel=1e-5)
    assert stats["exit_target"].item() == pytest.approx(target2.sum().item() / 8)
    assert stats["loss_spar"].item() == 0.0 and stats["loss_exit"].item() > 0
    # Every sample ran every block; exit_layer is what the rule would pick from the scores.
    assert stats["exit_layer"].item() == pytest.approx(rule_depths(e, 2, 4, 1.0, 0.95)[0].float().mean().item())


def test_oracle_loss_trains_the_gates_and_not_the_features() -> None:
    mcfg = tiny_model()
    tcfg = TrainConfig(mbrv=False, deep_supervision={2: 1.0, 3: 1.0, 4: 1.0}, exit_loss="oracle")
    net = build_model(mcfg)
    actor = BDTrackActor(tcfg, mcfg)
    batch = make_batch(4)
    out = actor.forward(TrainingModel(net), actor.prepare(batch, torch.device("cpu")))
    loss, stats = actor.compute_losses(batch, out)
    features = [p for n, p in net.named_parameters() if not n.startswith("exit_gates.")]
    gates = list(net.exit_gates.parameters())
    exit_part = tcfg.exit_loss_weight * oracle_exit_loss(out["exit_scores"], torch.ones_like(out["exit_scores"]))
    assert all(g is None for g in torch.autograd.grad(exit_part, features, allow_unused=True, retain_graph=True))
    gate_grads = torch.autograd.grad(loss, gates, retain_graph=True)
    assert all(float(g.abs().max()) > 0 for g in gate_grads)
    # The heads do not depend on the gates: no path from the task loss to them (every sample runs every block).
    heads = sum(o["score_map"].sum() + o["pred_boxes"].sum() for o in out["depth_outputs"].values())
    assert all(g is None for g in torch.autograd.grad(heads, gates, allow_unused=True))
    assert stats["loss_exit"].item() > 0


def test_paper_loss_with_deep_supervision_keeps_the_sparsity_term() -> None:
    mcfg = tiny_model()
    tcfg = TrainConfig(mbrv=False, deep_supervision={4: 1.0}, exit_loss="paper")
    actor = BDTrackActor(tcfg, mcfg)
    batch = make_batch(4)
    out = actor.forward(TrainingModel(build_model(mcfg)), actor.prepare(batch, torch.device("cpu")))
    _, stats = actor.compute_losses(batch, out)
    assert out["exit_scores"].requires_grad
    spar = sparsity_loss(out["exit_scores"], out["exit_mask"], 0.4)
    assert stats["loss_spar"].item() == pytest.approx(spar.item(), rel=1e-6) and spar.item() > 0
    assert stats["loss_exit"].item() == 0.0


def test_depth_budget_is_on_the_batch_mean() -> None:
    mcfg = tiny_model()
    tcfg = TrainConfig(mbrv=False, deep_supervision={4: 1.0}, exit_loss="oracle", depth_budget=2.5)
    net = build_model(mcfg)
    with torch.no_grad():  # e ≈ 0.2 and 0.3: the rule never exits, the soft depth is about 4
        net.exit_gates["2"].fc.bias.fill_(math.log(0.2 / 0.8))
        net.exit_gates["3"].fc.bias.fill_(math.log(0.3 / 0.7))
    actor = BDTrackActor(tcfg, mcfg)
    batch = make_batch(4)
    out = actor.forward(TrainingModel(net), actor.prepare(batch, torch.device("cpu")))
    _, stats = actor.compute_losses(batch, out)
    mean = soft_depth(out["exit_scores"].detach(), 2, 1.0, 0.95).mean().item()
    assert mean == pytest.approx(4.0, abs=0.01)
    assert stats["loss_budget"].item() == pytest.approx((mean - 2.5) ** 2, rel=1e-5)
    # Under budget: no penalty.
    actor = BDTrackActor(TrainConfig(mbrv=False, deep_supervision={4: 1.0}, exit_loss="oracle", depth_budget=4.0), mcfg)
    _, stats = actor.compute_losses(batch, actor.forward(TrainingModel(net), actor.prepare(batch, torch.device("cpu"))))
    assert stats["loss_budget"].item() == 0.0


def test_mbrv_at_every_supervised_depth() -> None:
    mcfg = tiny_model()
    tcfg = TrainConfig(deep_supervision={2: 1.0, 4: 3.0}, exit_loss="oracle", br_depths="every")
    net = build_model(mcfg)
    with torch.no_grad():  # blocks 2 and 3 amplified, so that L_br at depth 4 differs from depth 2
        for blk in net.backbone.blocks[2:]:
            blk.mlp.fc2.weight.mul_(20.0)
    actor = BDTrackActor(tcfg, mcfg, blur=_shift_blur)
    batch = make_batch(4)
    inputs = actor.prepare(batch, torch.device("cpu"))
    _, stats = actor.compute_losses(batch, actor.forward(TrainingModel(net), inputs))
    kz = mcfg.num_template_tokens
    br = {}
    for k in (2, 4):
        clean = net.forward_tokens(inputs["template"], inputs["search"], f"fixed:{k}")["tokens"][:, :kz]
        blurred = net.forward_tokens(inputs["template_blurred"], inputs["search"], f"fixed:{k}")["tokens"][:, :kz]
        br[k] = (clean - blurred).pow(2).sum(dim=(1, 2)).mean()
    assert stats["loss_br"].item() == pytest.approx(((br[2] + 3 * br[4]) / 4).item(), rel=1e-5)
    assert abs(br[2].item() - br[4].item()) > 0.05 * br[2].item(), br  # so that the weights matter


def test_mbrv_at_the_rule_depth_with_deep_supervision() -> None:
    mcfg = tiny_model()
    tcfg = TrainConfig(deep_supervision={2: 1.0, 4: 1.0}, exit_loss="oracle", br_depths="exit")
    net = build_model(mcfg)
    batch = make_batch(8)
    actor = BDTrackActor(tcfg, mcfg, blur=_shift_blur)
    inputs = actor.prepare(batch, torch.device("cpu"))
    with torch.no_grad():  # about half the samples exit at the first gate, the others at the second
        fc = net.exit_gates["2"].fc
        fc.weight.normal_(0, 20.0)
        tokens = net.tokens_by_depth(inputs["template"], inputs["search"], last=mcfg.n_enf)[-1]
        logits = fc(tokens[:, :, 0]).squeeze(1)
        fc.bias.add_(torch.logit(torch.tensor(0.95)) - logits.median())
        net.exit_gates["3"].fc.bias.fill_(3.0)
    out = actor.forward(TrainingModel(net), inputs)
    depths = out["exit_layer"].tolist()
    assert set(depths) == {2, 3}, depths
    kz = mcfg.num_template_tokens
    for i, k in enumerate(depths):
        row = slice(i, i + 1)
        clean = net.forward_tokens(inputs["template"][row], inputs["search"][row], f"fixed:{k}")["tokens"][:, :kz]
        blur = net.forward_tokens(inputs["template_blurred"][row], inputs["search"][row], f"fixed:{k}")["tokens"]
        torch.testing.assert_close(out["template_tokens"][row], clean, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(out["template_tokens_blurred"][row], blur[:, :kz], rtol=1e-5, atol=1e-5)
    _, stats = actor.compute_losses(batch, out)
    ref = blur_robust_loss(out["template_tokens"], out["template_tokens_blurred"])
    assert stats["loss_br"].item() == pytest.approx(ref.item(), rel=1e-6) and ref.item() > 0


# ---------------------------------------------------------------- config
def test_exit_training_config_keys() -> None:
    cfg = tiny_run(deep_supervision={2: 1.0, 4: 1.0}, exit_loss="oracle")
    assert cfg.train.supervised_depths == (2, 4)
    # Overrides and JSON (checkpoints) give the mapping with integer depths.
    over = apply_overrides(RunConfig, cfg, ["train.deep_supervision={2: 0, 3: 1, 4: 2}"])
    assert over.train.deep_supervision == {2: 0.0, 3: 1.0, 4: 2.0} and over.train.supervised_depths == (3, 4)
    data = json.loads(json.dumps(to_dict(cfg)))
    assert from_dict(RunConfig, data).train.deep_supervision == {2: 1.0, 4: 1.0}
    with pytest.raises(ConfigError, match=r"train\.deep_supervision=\{2: 1\.0\} needs depth 4"):
        tiny_run(deep_supervision={2: 1.0}, exit_loss="oracle")
    with pytest.raises(ConfigError, match=r"depths \[1, 5\] lie outside \[model\.n_enf=2, model\.depth=4\]"):
        tiny_run(deep_supervision={1: 1.0, 5: 1.0, 4: 1.0})
    with pytest.raises(ConfigError, match=r"train\.exit_loss='bert' is not one of paper, oracle"):
        TrainConfig(exit_loss="bert")
    with pytest.raises(ConfigError, match=r"no depth with a weight > 0"):
        TrainConfig(deep_supervision={4: 0.0})
    with pytest.raises(ConfigError, match=r"train\.depth_budget=1\.5 lies outside"):
        tiny_run(deep_supervision={4: 1.0}, exit_loss="oracle", depth_budget=1.5)
    # No gates, no oracle target to check.
    assert tiny_run(model=dict(deem=False), exit_loss="oracle").train.exit_loss == "oracle"


# ---------------------------------------------------------------- through the real training loop
def test_gates_learn_the_oracle_targets(tmp_path: Path) -> None:
    steps = 40
    cfg = tiny_run(
        epochs=1,
        batch_size=8,
        data=dict(samples_per_epoch=8 * steps),
        lr=3e-3,
        mbrv=True,
        deep_supervision={2: 1.0, 3: 1.0, 4: 1.0},
        exit_loss="oracle",
        checkpoint_every_epochs=1,
    )
    batch = make_batch(8)
    train_run(cfg, tmp_path / "run", resume=None, batches=lambda e, s: itertools.repeat(batch, steps - s))
    records = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    rows = [r for r in records if r["type"] == "step"]
    assert {"loss_exit", "loss_budget", "iou_at_2", "iou_at_3", "iou_at_4", "exit_target"} <= set(rows[0])
    first = sum(r["loss_exit"] for r in rows[:5]) / 5
    last = sum(r["loss_exit"] for r in rows[-5:]) / 5
    assert last < 0.7 * first, (first, last)


def test_presets_train_the_exits_on_the_oracle() -> None:
    for name in ("bdtrack_deit_tiny", "bdtrack_vit_tiny", "cpu_small"):
        t = load_run_config(name).train
        assert (t.exit_loss, t.supervised_depths, t.exit_delta, t.br_depths) == (
            "oracle",
            (7, 8, 9, 10, 11, 12),
            0.05,
            "every",
        ), name
    paper = load_run_config("bdtrack_deit_tiny", ["train.exit_loss=paper", "train.deep_supervision={}"]).train
    assert (paper.exit_loss, paper.supervised_depths) == ("paper", ())
