"""The losses of BDTrack (the paper's §3.2–§3.4; the task losses are OSTrack's).

* :func:`gaussian_heatmap`: the GT score map, a Gaussian at the rounded GT centre with CornerNet's
  radius (min overlap 0.7) in the lineage's "bug version", truncated to an integer, σ = (2r+1)/6.
* :func:`focal_loss`: weighted focal loss (α 2, β 4), normalised by the positives of the whole batch.
* :func:`giou_loss` and :func:`l1_loss` on x1y1x2y2 boxes (GT clamped to [0, 1] by the caller).
* :func:`blur_robust_loss`: L_br, the squared distance of the clean and blurred template tokens.
* :func:`sparsity_loss`: L_spar, (mean examined exit score − τ)² per sample.
* :func:`oracle_exit_loss`: the binary cross-entropy of the exit scores against per-sample targets.

All take and return float32 tensors; the actor casts autocast outputs up before calling them.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def box_cxcywh_to_xyxy(boxes: torch.Tensor) -> torch.Tensor:
    cx, cy, w, h = boxes.unbind(-1)
    return torch.stack([cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h], dim=-1)


def box_xywh_to_xyxy(boxes: torch.Tensor) -> torch.Tensor:
    x, y, w, h = boxes.unbind(-1)
    return torch.stack([x, y, x + w, y + h], dim=-1)


def gaussian_radius(wh: torch.Tensor, min_overlap: float = 0.7) -> torch.Tensor:
    """CornerNet's Gaussian radius for boxes of size ``wh`` (N, 2), in the lineage's "bug version".

    Each of the three quadratics is solved as (b + sqrt(b² − 4ac)) / 2 (not / 2a), as CornerNet's and
    OSTrack's code does; the smallest root wins (in practice the third, ≈ 0.273·side for squares).
    """
    w, h = wh[..., 0], wh[..., 1]
    b1 = h + w
    c1 = w * h * (1 - min_overlap) / (1 + min_overlap)
    r1 = (b1 + torch.sqrt(b1**2 - 4 * c1)) / 2
    b2 = 2 * (h + w)
    c2 = (1 - min_overlap) * w * h
    r2 = (b2 + torch.sqrt(b2**2 - 16 * c2)) / 2
    a3 = 4 * min_overlap
    b3 = -2 * min_overlap * (h + w)
    c3 = (min_overlap - 1) * w * h
    r3 = (b3 + torch.sqrt(b3**2 - 4 * a3 * c3)) / 2
    return torch.minimum(r1, torch.minimum(r2, r3))


def gaussian_heatmap(boxes: torch.Tensor, size: int, min_overlap: float = 0.7) -> torch.Tensor:
    """GT score maps (B, size, size) for normalised (x1, y1, w, h) boxes (B, 4) in search-crop coordinates.

    The box is scaled to map cells; the centre is rounded (half to even, as ``torch.round``); the radius
    is :func:`gaussian_radius` clamped at 0 and truncated to an integer; the Gaussian
    exp(−(dx² + dy²)/(2σ²)), σ = (2r + 1)/6, is drawn on the (2r+1)² window around the centre, values
    below float64 eps of its peak set to 0, clipped to the map. A centre outside the map leaves only the
    part of the window inside it (no value 1, so no positive).
    """
    cells = boxes.detach().float() * size
    wh = cells[:, 2:]
    center = torch.round(cells[:, :2] + wh / 2)
    radius = gaussian_radius(wh, min_overlap).clamp_min(0).to(torch.int64)
    sigma = (2 * radius + 1).double() / 6.0
    grid = torch.arange(size, device=boxes.device, dtype=torch.float64)
    dx = grid.view(1, 1, size) - center[:, 0].double().view(-1, 1, 1)
    dy = grid.view(1, size, 1) - center[:, 1].double().view(-1, 1, 1)
    r = radius.double().view(-1, 1, 1)
    g = torch.exp(-(dx**2 + dy**2) / (2 * sigma.view(-1, 1, 1) ** 2))
    inside = (dx.abs() <= r) & (dy.abs() <= r) & (g >= torch.finfo(torch.float64).eps)
    return torch.where(inside, g, torch.zeros_like(g)).float()


def focal_loss(
    pred: torch.Tensor,
    gt: torch.Tensor,
    alpha: float = 2.0,
    beta: float = 4.0,
    num_pos: torch.Tensor | float | None = None,
    world_size: int = 1,
) -> torch.Tensor:
    """Weighted focal loss of CornerNet as OSTrack uses it.

    pos = (gt == 1): log(p)·(1 − p)^α; neg = (gt < 1): log(1 − p)·p^α·(1 − gt)^β; the loss is
    −(Σpos + Σneg) / (number of positives in the batch), or −Σneg when the batch has none.

    Args:
        pred: Predicted score map, any shape with as many elements as ``gt``; clamped at 1e-12.
        gt: Target map of the same shape (from :func:`gaussian_heatmap`).
        num_pos: Positives of the *global* batch when the batch is split over processes (default: the
            positives of ``gt``).
        world_size: Number of processes the batch is split over; with the global ``num_pos`` the mean of
            the per-process losses equals the loss of the whole batch.
    """
    pred = pred.reshape(gt.shape).float().clamp_min(1e-12)
    gt = gt.float()
    pos = gt.eq(1).float()
    neg = gt.lt(1).float()
    pos_loss = (torch.log(pred) * (1 - pred).pow(alpha) * pos).sum()
    neg_loss = (torch.log(1 - pred) * pred.pow(alpha) * (1 - gt).pow(beta) * neg).sum()
    n = pos.sum() if num_pos is None else torch.as_tensor(num_pos, dtype=torch.float32, device=gt.device)
    denom = torch.where(n > 0, n, torch.ones_like(n)) / world_size
    return -(pos_loss + neg_loss) / denom


def giou_loss(pred_xyxy: torch.Tensor, gt_xyxy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """mean(1 − GIoU) over matched box pairs (N, 4); returns (loss, IoU per pair)."""
    for name, b in (("predicted", pred_xyxy), ("ground-truth", gt_xyxy)):
        if bool((b[:, 2:] < b[:, :2]).any()):
            bad = int((b[:, 2:] < b[:, :2]).any(dim=1).nonzero()[0])
            raise ValueError(f"{name} box {b[bad].tolist()} has x2 < x1 or y2 < y1 (batch row {bad})")
    area_p = (pred_xyxy[:, 2] - pred_xyxy[:, 0]) * (pred_xyxy[:, 3] - pred_xyxy[:, 1])
    area_g = (gt_xyxy[:, 2] - gt_xyxy[:, 0]) * (gt_xyxy[:, 3] - gt_xyxy[:, 1])
    lt = torch.maximum(pred_xyxy[:, :2], gt_xyxy[:, :2])
    rb = torch.minimum(pred_xyxy[:, 2:], gt_xyxy[:, 2:])
    inter = (rb - lt).clamp_min(0).prod(dim=1)
    union = area_p + area_g - inter
    iou = inter / union
    enc = torch.maximum(pred_xyxy[:, 2:], gt_xyxy[:, 2:]) - torch.minimum(pred_xyxy[:, :2], gt_xyxy[:, :2])
    enc_area = enc.clamp_min(0).prod(dim=1)
    giou = iou - (enc_area - union) / enc_area
    return (1 - giou).mean(), iou


def l1_loss(pred_xyxy: torch.Tensor, gt_xyxy: torch.Tensor) -> torch.Tensor:
    """Mean absolute difference over all coordinates."""
    return F.l1_loss(pred_xyxy, gt_xyxy)


def blur_robust_loss(clean: torch.Tensor, blurred: torch.Tensor) -> torch.Tensor:
    """L_br: Σ over template tokens and channels of (t(Z, X) − t(Z′, X))², mean over the batch.

    Args:
        clean: Template tokens of the clean pass at each sample's exit (B, K_z, d), before the final norm.
        blurred: The same tokens of the blurred pass [Z′, X] at the same depth.
    """
    if clean.shape != blurred.shape:
        raise ValueError(f"clean tokens {tuple(clean.shape)} and blurred tokens {tuple(blurred.shape)} differ in shape")
    diff = clean.float() - blurred.float()
    return diff.pow(2).sum(dim=(1, 2)).mean()


def sparsity_loss(exit_scores: torch.Tensor, exit_mask: torch.Tensor, target: float) -> torch.Tensor:
    """L_spar: per sample (mean of the examined exit scores − τ)², mean over the batch.

    A sample with no examined gate (a model without gates) contributes 0.
    """
    if exit_scores.numel() == 0:
        return exit_scores.new_zeros(())
    mask = exit_mask.float()
    count = mask.sum(dim=1)
    mean = (exit_scores.float() * mask).sum(dim=1) / count.clamp_min(1)
    per_sample = torch.where(count > 0, (mean - target) ** 2, torch.zeros_like(mean))
    return per_sample.mean()


def oracle_exit_loss(exit_scores: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy of the exit scores e (B, G) against 0/1 targets (B, G), mean over all entries.

    Written out in float32 (e clamped to [1e-6, 1 − 1e-6]) rather than ``F.binary_cross_entropy``, which
    autocast refuses on CUDA.
    """
    if exit_scores.numel() == 0:
        return exit_scores.new_zeros(())
    e = exit_scores.float().clamp(1e-6, 1 - 1e-6)
    t = targets.float()
    return -(t * torch.log(e) + (1 - t) * torch.log(1 - e)).mean()
