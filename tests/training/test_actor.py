"""The actor: normalisation, the MBRV second pass, the DEEM switches and the total loss."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tests.training.train_helpers import make_batch, tiny_model

from bdtrack.models import build_model
from bdtrack.models.preprocess import ImageNormalize, Normalize
from bdtrack.training.actor import BDTrackActor, TrainingModel
from bdtrack.training.config import TrainConfig
from bdtrack.training.losses import (
    box_cxcywh_to_xyxy,
    box_xywh_to_xyxy,
    focal_loss,
    gaussian_heatmap,
    giou_loss,
    l1_loss,
    sparsity_loss,
)


def _identity_blur(images: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    return images.clone()


def _shift_blur(images: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    # A stand-in degradation (a box filter along x): the tests here check the second pass, not the blur.
    return (images + images.roll(1, dims=-1) + images.roll(-1, dims=-1)) / 3


def test_image_normalize_matches_tracking_normalize() -> None:
    u8 = np.random.default_rng(0).integers(0, 256, size=(2, 8, 8, 3), dtype=np.uint8)
    ref = Normalize()(torch.from_numpy(u8))
    ours = ImageNormalize()(torch.from_numpy(u8).permute(0, 3, 1, 2).float() / 255.0)
    torch.testing.assert_close(ours, ref, rtol=1e-5, atol=1e-5)


def test_total_loss_is_the_weighted_sum() -> None:
    mcfg = tiny_model()
    tcfg = TrainConfig(mbrv=True)
    net = build_model(mcfg)
    actor = BDTrackActor(tcfg, mcfg, blur=_shift_blur)
    batch = make_batch(4)
    out = actor.forward(TrainingModel(net), actor.prepare(batch, torch.device("cpu")))
    loss, stats = actor.compute_losses(batch, out)

    gt = batch["search_box"]
    heat = gaussian_heatmap(gt, mcfg.feat_size)
    cls = focal_loss(out["score_map"], heat)
    pred, target = box_cxcywh_to_xyxy(out["pred_boxes"]), box_xywh_to_xyxy(gt).clamp(0, 1)
    giou, iou = giou_loss(pred, target)
    l1 = l1_loss(pred, target)
    br = (out["template_tokens"] - out["template_tokens_blurred"]).pow(2).sum(dim=(1, 2)).mean()
    spar = sparsity_loss(out["exit_scores"], out["exit_mask"], 0.4)
    expect = cls + 2 * giou + 5 * l1 + 1e-4 * br + 1e3 * spar
    assert loss.item() == pytest.approx(expect.item(), rel=1e-6)
    for key, value in (
        ("loss_cls", cls),
        ("loss_giou", giou),
        ("loss_l1", l1),
        ("loss_br", br),
        ("loss_spar", spar),
        ("iou", iou.mean()),
    ):
        assert stats[key].item() == pytest.approx(value.item(), rel=1e-6), key
    assert br.item() > 0 and spar.item() > 0
    assert not any(v.requires_grad for v in stats.values())


def test_blurred_pass_follows_clean_exit_depth() -> None:
    mcfg = tiny_model()
    net = build_model(mcfg)
    model = TrainingModel(net)
    batch = make_batch(8)
    # Identical template: the second pass at the same depth reproduces the clean tokens exactly.
    actor = BDTrackActor(TrainConfig(), mcfg, blur=_identity_blur)
    out = actor.forward(model, actor.prepare(batch, torch.device("cpu")))
    torch.testing.assert_close(out["template_tokens_blurred"], out["template_tokens"], rtol=0, atol=0)
    _, stats = actor.compute_losses(batch, out)
    assert stats["loss_br"].item() == 0.0
    # Gates that exit some samples after 2 blocks and the others after 3 (e ≈ 0.95 at the second gate).
    actor = BDTrackActor(TrainConfig(), mcfg, blur=_shift_blur)
    inputs = actor.prepare(batch, torch.device("cpu"))
    with torch.no_grad():
        fc = net.exit_gates["2"].fc
        fc.weight.normal_(0, 20.0)
        logits = fc(net.tokens_by_depth(inputs["template"], inputs["search"], last=mcfg.n_enf)[-1][:, :, 0]).squeeze(1)
        fc.bias.add_(torch.logit(torch.tensor(0.95)) - logits.median())  # about half exit at the first gate
        net.exit_gates["3"].fc.bias.fill_(3.0)
    out = actor.forward(model, inputs)
    depths = out["exit_layer"].tolist()
    assert set(depths) == {2, 3}, depths
    ref = net.forward_tokens(inputs["template_blurred"], inputs["search"], exec_blocks=torch.tensor(depths))
    torch.testing.assert_close(out["template_tokens_blurred"], ref["tokens"][:, : mcfg.num_template_tokens])
    # Under the DEEM rule the blurred template would exit elsewhere; following the clean depth is the point.
    own = net.forward_tokens(inputs["template_blurred"], inputs["search"])
    assert ref["exit_layer"].tolist() == depths
    assert own["exit_layer"].shape == (8,)


def test_gradients_flow_through_both_passes() -> None:
    mcfg = tiny_model()
    net = build_model(mcfg)
    model = TrainingModel(net)
    actor = BDTrackActor(TrainConfig(), mcfg, blur=_shift_blur)
    inputs = actor.prepare(make_batch(2), torch.device("cpu"))
    clean = inputs["template"].requires_grad_(True)
    blurred = inputs["template_blurred"].requires_grad_(True)
    out = model(clean, inputs["search"], blurred)
    from bdtrack.training.losses import blur_robust_loss

    blur_robust_loss(out["template_tokens"], out["template_tokens_blurred"]).backward()
    assert clean.grad is not None and clean.grad.abs().sum() > 0
    assert blurred.grad is not None and blurred.grad.abs().sum() > 0


def test_gates_learn_from_sparsity_loss_only() -> None:
    mcfg = tiny_model()
    net = build_model(mcfg)
    tcfg = TrainConfig(mbrv=False)
    actor = BDTrackActor(tcfg, mcfg)
    batch = make_batch(4)
    out = actor.forward(TrainingModel(net), actor.prepare(batch, torch.device("cpu")))
    loss, stats = actor.compute_losses(batch, out)
    task = loss - tcfg.spar_weight * sparsity_loss(out["exit_scores"], out["exit_mask"], tcfg.spar_target)
    gate_params = list(net.exit_gates.parameters())
    grads = torch.autograd.grad(task, gate_params, allow_unused=True, retain_graph=True)
    assert all(g is None or float(g.abs().max()) < 1e-6 * float(stats["loss"]) for g in grads)
    spar_grads = torch.autograd.grad(loss, gate_params, allow_unused=True)
    assert any(g is not None and float(g.abs().max()) > 0 for g in spar_grads)


def test_deem_starts_after_epoch() -> None:
    mcfg = tiny_model()
    net = build_model(mcfg)
    tcfg = TrainConfig(mbrv=False, deem_start_epoch=2)
    actor = BDTrackActor(tcfg, mcfg)
    batch = make_batch(4)
    model = TrainingModel(net)
    actor.begin_epoch(1)
    out = actor.forward(model, actor.prepare(batch, torch.device("cpu")))
    _, stats = actor.compute_losses(batch, out)
    assert out["exit_layer"].tolist() == [4, 4, 4, 4]  # full depth
    assert stats["loss_spar"].item() == 0.0 and not out["exit_scores"].requires_grad
    actor.begin_epoch(2)
    out = actor.forward(model, actor.prepare(batch, torch.device("cpu")))
    _, stats = actor.compute_losses(batch, out)
    assert out["exit_layer"].tolist() == [3, 3, 3, 3]  # fresh gates: e ≈ 0.5 + 0.5 ≥ 0.95 at the 2nd gate
    assert stats["loss_spar"].item() > 0


def test_no_deem_model_has_no_sparsity_term() -> None:
    mcfg = tiny_model(deem=False)
    actor = BDTrackActor(TrainConfig(mbrv=False), mcfg)
    batch = make_batch(2)
    out = actor.forward(TrainingModel(build_model(mcfg)), actor.prepare(batch, torch.device("cpu")))
    _, stats = actor.compute_losses(batch, out)
    assert stats["loss_spar"].item() == 0.0 and "exit_score" not in stats
    assert out["exit_layer"].tolist() == [4, 4]


def test_prepare_checks_the_batch() -> None:
    mcfg = tiny_model()
    actor = BDTrackActor(TrainConfig(mbrv=False), mcfg)
    batch = make_batch(2)
    with pytest.raises(KeyError, match=r"search_box"):
        actor.prepare({k: v for k, v in batch.items() if k != "search_box"}, torch.device("cpu"))
    with pytest.raises(ValueError, match=r"model\.search_size=64"):
        actor.prepare(make_batch(2, search=128), torch.device("cpu"))
    inputs = actor.prepare(batch, torch.device("cpu"))
    assert set(inputs) == {"template", "search"}


def test_losses_stay_finite_with_bf16_outputs() -> None:
    mcfg = tiny_model()
    actor = BDTrackActor(TrainConfig(mbrv=False), mcfg)
    batch = make_batch(2)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = actor.forward(TrainingModel(build_model(mcfg)), actor.prepare(batch, torch.device("cpu")))
    # A saturated score map: in bf16 the head's upper clamp 1 − 1e-4 is exactly 1.
    out["score_map"] = torch.ones_like(out["score_map"])
    assert out["score_map"].dtype == torch.bfloat16
    loss, stats = actor.compute_losses(batch, out)
    assert torch.isfinite(loss) and stats["loss_cls"].item() > 100


def test_pairs_without_a_size_target_give_the_size_head_no_gradient() -> None:
    mcfg = tiny_model()
    net = build_model(mcfg)
    actor = BDTrackActor(TrainConfig(mbrv=False), mcfg)
    size_bias = net.box_head.conv5_size.bias

    def size_grad(flags: list[float]):
        batch = make_batch(4)
        batch["size_supervised"] = torch.tensor(flags)
        out = actor.forward(TrainingModel(net), actor.prepare(batch, torch.device("cpu")))
        loss, stats = actor.compute_losses(batch, out)
        (grad,) = torch.autograd.grad(loss, [size_bias])
        return grad, stats, batch, out

    grad, stats, batch, out = size_grad([0.0, 0.0, 0.0, 0.0])
    assert float(grad.abs().max()) == 0.0
    # The centre still counts: the IoU is that of the true size at the predicted centre.
    pred = out["pred_boxes"].detach()
    gt = batch["search_box"]
    cx, cy = pred[:, 0], pred[:, 1]
    x1 = torch.maximum(cx - gt[:, 2] / 2, gt[:, 0])
    y1 = torch.maximum(cy - gt[:, 3] / 2, gt[:, 1])
    x2 = torch.minimum(cx + gt[:, 2] / 2, gt[:, 0] + gt[:, 2])
    y2 = torch.minimum(cy + gt[:, 3] / 2, gt[:, 1] + gt[:, 3])
    inter = (x2 - x1).clamp_min(0) * (y2 - y1).clamp_min(0)
    area = gt[:, 2] * gt[:, 3]
    assert float(stats["iou"]) == pytest.approx(float((inter / (2 * area - inter)).mean()), abs=1e-5)
    grad, _, _, _ = size_grad([1.0, 0.0, 0.0, 0.0])
    assert float(grad.abs().max()) > 0.0
