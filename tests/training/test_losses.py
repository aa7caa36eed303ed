"""Each loss against values worked out by hand on small tensors (L_spar, L_br and OSTrack's task losses)."""

from __future__ import annotations

import math

import pytest
import torch

from bdtrack.training.losses import (
    blur_robust_loss,
    box_cxcywh_to_xyxy,
    box_xywh_to_xyxy,
    focal_loss,
    gaussian_heatmap,
    gaussian_radius,
    giou_loss,
    l1_loss,
    sparsity_loss,
)


def _radius_by_hand(w: float, h: float, o: float = 0.7) -> float:
    r1 = ((h + w) + math.sqrt((h + w) ** 2 - 4 * w * h * (1 - o) / (1 + o))) / 2
    r2 = (2 * (h + w) + math.sqrt(4 * (h + w) ** 2 - 16 * (1 - o) * w * h)) / 2
    r3 = (-2 * o * (h + w) + math.sqrt(4 * o * o * (h + w) ** 2 - 16 * o * (o - 1) * w * h)) / 2
    return min(r1, r2, r3)


def test_gaussian_radius_bug_version() -> None:
    # Square of side 4 cells: third root (−11.2 + √179.2)/2 = 1.0933 → the "0.273·side" of the lineage.
    r = gaussian_radius(torch.tensor([[4.0, 4.0], [3.6, 3.6], [6.0, 2.0], [10.0, 7.0]]))
    assert r[0].item() == pytest.approx((-11.2 + math.sqrt(179.2)) / 2, rel=1e-6)
    for i, (w, h) in enumerate([(4, 4), (3.6, 3.6), (6, 2), (10, 7)]):
        assert r[i].item() == pytest.approx(_radius_by_hand(w, h), rel=1e-5)
    assert r.clamp_min(0).to(torch.int64).tolist() == [1, 0, 0, 2]


def test_heatmap_values_by_hand() -> None:
    # (0.25, 0.25, 0.25, 0.25) on a 16-map: cells (4, 4, 4, 4), centre (6, 6), r = 1, σ = 0.5.
    heat = gaussian_heatmap(torch.tensor([[0.25, 0.25, 0.25, 0.25]]), 16)
    assert heat.shape == (1, 16, 16)
    expect = torch.zeros(16, 16)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            expect[6 + dy, 6 + dx] = math.exp(-(dx * dx + dy * dy) / (2 * 0.25))
    torch.testing.assert_close(heat[0], expect, rtol=1e-6, atol=1e-7)
    assert heat[0, 6, 6] == 1.0 and int(heat.eq(1).sum()) == 1


def test_heatmap_small_box_is_single_peak_and_rounding() -> None:
    # Side 3 cells → radius 0: one cell at 1. Centre x 5 + 1.5 = 6.5 → round half to even → 6;
    # centre y 2 + 1.5 = 3.5 → 4.
    box = torch.tensor([[5 / 16, 2 / 16, 3 / 16, 3 / 16]])
    heat = gaussian_heatmap(box, 16)[0]
    assert int((heat > 0).sum()) == 1
    assert heat[4, 6] == 1.0


def test_heatmap_centre_outside_map_has_no_positive() -> None:
    # Centre rounds to x = 16 (outside): only the clipped left part of the window remains.
    box = torch.tensor([[14 / 16, 6 / 16, 4 / 16, 4 / 16]])  # cx = 16, r = 1
    heat = gaussian_heatmap(box, 16)[0]
    assert int(heat.eq(1).sum()) == 0
    assert heat[8, 15].item() == pytest.approx(math.exp(-2), rel=1e-6)
    assert int((heat > 0).sum()) == 3


def test_focal_loss_by_hand() -> None:
    gt = torch.tensor([[[1.0, 0.5], [0.0, 0.0]]])
    pred = torch.tensor([[[0.8, 0.3], [0.1, 0.2]]])
    pos = math.log(0.8) * 0.2**2
    neg = math.log(0.7) * 0.3**2 * 0.5**4 + math.log(0.9) * 0.1**2 + math.log(0.8) * 0.2**2
    assert focal_loss(pred, gt).item() == pytest.approx(-(pos + neg), rel=1e-6)
    # Normalised by the positives of the whole batch: two samples, each with one positive.
    both = focal_loss(pred.repeat(2, 1, 1), gt.repeat(2, 1, 1))
    assert both.item() == pytest.approx(-(pos + neg), rel=1e-6)
    # No positive: −Σneg.
    gt0 = torch.tensor([[[0.5, 0.5], [0.0, 0.0]]])
    neg0 = math.log(0.2) * 0.8**2 * 0.5**4 + math.log(0.7) * 0.3**2 * 0.5**4
    neg0 += math.log(0.9) * 0.01 + math.log(0.8) * 0.04
    assert focal_loss(pred, gt0).item() == pytest.approx(-neg0, rel=1e-6)


def test_focal_loss_split_over_processes_equals_whole_batch() -> None:
    torch.manual_seed(0)
    gt = gaussian_heatmap(
        torch.tensor([[0.3, 0.3, 0.3, 0.3], [0.1, 0.5, 0.2, 0.2], [0.95, 0.4, 0.1, 0.1], [0.2, 0.2, 0.5, 0.4]]), 8
    )
    pred = torch.rand(4, 8, 8).clamp(1e-4, 1 - 1e-4)
    whole = focal_loss(pred, gt)
    n = gt.eq(1).sum()
    halves = [focal_loss(pred[i : i + 2], gt[i : i + 2], num_pos=n, world_size=2) for i in (0, 2)]
    assert int(n) == 3  # the third box's centre lies outside the map
    assert ((halves[0] + halves[1]) / 2).item() == pytest.approx(whole.item(), rel=1e-6)


def test_giou_and_l1_by_hand() -> None:
    # (0,0,2,2) vs (1,1,3,3) in units of 1/4: intersection 1, union 7, enclosure 9.
    pred = torch.tensor([[0.0, 0.0, 0.5, 0.5]])
    gt = torch.tensor([[0.25, 0.25, 0.75, 0.75]])
    loss, iou = giou_loss(pred, gt)
    assert iou.item() == pytest.approx(1 / 7, rel=1e-6)
    assert loss.item() == pytest.approx(1 - (1 / 7 - 2 / 9), rel=1e-6)
    assert l1_loss(pred, gt).item() == pytest.approx(0.25, rel=1e-6)
    # Identical boxes: GIoU 1, loss 0; disjoint: IoU 0 and GIoU < 0.
    same, iou1 = giou_loss(gt, gt)
    assert same.item() == pytest.approx(0.0, abs=1e-7) and iou1.item() == pytest.approx(1.0)
    far, iou0 = giou_loss(torch.tensor([[0.0, 0.0, 0.1, 0.1]]), torch.tensor([[0.9, 0.9, 1.0, 1.0]]))
    assert iou0.item() == 0.0 and far.item() == pytest.approx(1 + (1 - 0.02) / 1, rel=1e-6)


def test_giou_rejects_inverted_box() -> None:
    with pytest.raises(ValueError, match="x2 < x1"):
        giou_loss(torch.tensor([[0.5, 0.0, 0.2, 0.4]]), torch.tensor([[0.0, 0.0, 0.5, 0.5]]))


def test_box_conversions() -> None:
    assert box_cxcywh_to_xyxy(torch.tensor([[0.5, 0.5, 0.2, 0.4]])).tolist()[0] == pytest.approx([0.4, 0.3, 0.6, 0.7])
    assert box_xywh_to_xyxy(torch.tensor([[0.1, 0.2, 0.3, 0.4]])).tolist()[0] == pytest.approx([0.1, 0.2, 0.4, 0.6])


def test_blur_robust_loss_by_hand() -> None:
    clean = torch.tensor([[[1.0, 2.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]])
    blurred = torch.tensor([[[0.0, 0.0], [0.0, 1.0]], [[3.0, 0.0], [0.0, 0.0]]])
    # Sample 0: 1 + 4 + 0 + 1 = 6; sample 1: 9 → mean 7.5.
    assert blur_robust_loss(clean, blurred).item() == pytest.approx(7.5)
    with pytest.raises(ValueError, match="differ in shape"):
        blur_robust_loss(clean, blurred[:, :1])


def test_sparsity_loss_by_hand() -> None:
    scores = torch.tensor([[0.5, 0.7, 0.9], [0.1, 0.8, 0.0]])
    mask = torch.tensor([[True, True, False], [True, False, False]])
    # Sample 0: mean(0.5, 0.7) = 0.6 → 0.04; sample 1: 0.1 → 0.09; mean 0.065.
    assert sparsity_loss(scores, mask, 0.4).item() == pytest.approx(0.065, rel=1e-6)
    assert sparsity_loss(scores[:, :0], mask[:, :0], 0.4).item() == 0.0
