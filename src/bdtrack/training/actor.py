"""The actor: turns a batch and the network's outputs into BDTrack's losses (pytracking's "actor").

A batch (the data side's contract) is a dict of tensors: ``template`` (B,3,Ht,Wt) and ``search``
(B,3,Hs,Ws) float RGB in [0, 1], not normalised; ``template_box`` and ``search_box`` (B,4) normalised
(x1, y1, w, h) in crop coordinates. :meth:`BDTrackActor.prepare` moves it to the device, blurs the
template for MBRV (before normalisation) and normalises with the ImageNet mean/std;
:class:`TrainingModel` runs the clean pass and the blurred pass at the clean pass's exit depth in one
forward (so DistributedDataParallel sees one forward per step); :meth:`BDTrackActor.compute_losses` gives
L = L_cls + 2·L_iou + 5·L_L1 + ρ·L_br + γ·L_spar and a dict of detached stats.

With ``train.deep_supervision`` every sample runs every block and the task loss is the weighted mean over
the supervised depths; with ``train.exit_loss=oracle`` the gates learn, by a binary cross-entropy, whether
exiting at their depth keeps the IoU of full depth (docs/method.md, "Training the exit gates").
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from bdtrack.config import DYNAMIC, FULL, ModelConfig
from bdtrack.models.bdtrack import BDTrackNet
from bdtrack.models.exits import oracle_targets, soft_depth
from bdtrack.models.preprocess import ImageNormalize
from bdtrack.training.config import TrainConfig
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

BATCH_KEYS = ("template", "search", "template_box", "search_box")


class TrainingModel(nn.Module):
    """The module that the optimiser (and DDP) sees: the network plus MBRV's second pass.

    Args:
        net: The BDTrack network.
    """

    def __init__(self, net: BDTrackNet) -> None:
        super().__init__()
        self.net = net

    def forward(
        self,
        template: torch.Tensor,
        search: torch.Tensor,
        template_blurred: torch.Tensor | None = None,
        deem_active: bool = True,
        heads: tuple[int, ...] = (),
        gate_grad: bool = True,
        br_every: bool = False,
    ) -> dict[str, torch.Tensor]:
        """Clean pass [Z, X] (the DEEM rule when ``deem_active``, else full depth) and, when a blurred
        template is given, the pass [Z′, X] with each sample running as many blocks as in the clean pass.

        With ``heads`` (deep supervision) the clean pass is :meth:`BDTrackNet.forward_deep` (``gate_grad``
        as there) and the blurred pass gives the template tokens at every depth of ``heads``
        (``br_every``) or at the depth the DEEM rule picks from the clean scores (full depth while DEEM
        is inactive).

        Returns:
            The network's outputs plus ``template_tokens_blurred`` (B, K_z, d) with MBRV, or, with
            ``br_every``, ``template_tokens_at`` / ``template_tokens_blurred_at`` ({depth: (B, K_z, d)}).
            Without DEEM active the exit scores come back detached, so no parameter is reachable from the
            outputs without reaching the loss (what DDP's unused-parameter search relies on).
        """
        kz = self.net.cfg.num_template_tokens
        if heads:
            out = self.net.forward_deep(template, search, heads, gate_grad=gate_grad)
            depth_tokens = out.pop("depth_tokens")
            if not deem_active:
                out["exit_layer"] = torch.full_like(out["exit_layer"], self.net.cfg.depth)
        else:
            out = self.net(template, search, policy=DYNAMIC if deem_active else FULL)
        if not deem_active:
            out["exit_scores"] = out["exit_scores"].detach()
        if template_blurred is None:
            return out
        if heads and br_every:
            blurred_tokens = self.net.tokens_by_depth(template_blurred, search, last=max(heads))
            out["template_tokens_at"] = {k: depth_tokens[k][:, :kz] for k in heads}
            out["template_tokens_blurred_at"] = {k: blurred_tokens[k][:, :kz] for k in heads}
            return out
        if heads:
            rows = torch.arange(template.shape[0], device=template.device)
            out["template_tokens"] = torch.stack([t[:, :kz] for t in depth_tokens])[out["exit_layer"], rows]
        blurred = self.net.forward_tokens(template_blurred, search, exec_blocks=out["exit_layer"])
        out["template_tokens_blurred"] = blurred["tokens"][:, :kz]
        return out


def _identity(t: torch.Tensor) -> torch.Tensor:
    return t


class BDTrackActor:
    """Batch → inputs → losses, with the switches of :class:`TrainConfig`.

    Args:
        cfg: The training config (loss weights, MBRV, τ, DEEM start).
        model_cfg: The model config (feature-map size, whether gates exist).
        world_size / rank: Processes the global batch is split over, and this one.
        reduce_sum: Sums a tensor over processes (identity in one process); used for the number of
            positives that normalises the focal loss over the global batch.
        blur: ``blur(images, generator) -> images`` on a [0, 1] batch; default :meth:`motion_blur`.
    """

    def __init__(
        self,
        cfg: TrainConfig,
        model_cfg: ModelConfig,
        world_size: int = 1,
        reduce_sum: Callable[[torch.Tensor], torch.Tensor] = _identity,
        blur: Callable[..., torch.Tensor] | None = None,
        rank: int = 0,
    ) -> None:
        self.cfg = cfg
        self.model_cfg = model_cfg
        self.world_size = world_size
        self.rank = rank
        self.reduce_sum = reduce_sum
        self.normalize = ImageNormalize()
        self.blur = blur if blur is not None else self.motion_blur
        self.deem_active = model_cfg.deem and cfg.deem_start_epoch == 0

    def motion_blur(self, images: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """m(Z) of :mod:`bdtrack.data.blur`, a fresh kernel per sample, the same for any process count.

        In one process: ``random_motion_blur``. With W processes the kernels are drawn for the whole
        global batch from the (shared) step generator and this process keeps rows rank, rank + W, …,
        the global rows its local samples are (:class:`bdtrack.data.sampler.EpochSampler`).
        """
        from bdtrack.data.blur import motion_blur, random_motion_blur, sample_blur_params

        if self.world_size == 1:
            return random_motion_blur(images, generator)
        n = images.shape[0]
        lengths, angles, kinds = sample_blur_params(n * self.world_size, generator)
        rows = slice(self.rank, n * self.world_size, self.world_size)
        return motion_blur(images, lengths[rows], angles[rows], kinds[rows])

    def begin_epoch(self, epoch: int) -> None:
        """DEEM routes the samples (and L_spar counts) from ``train.deem_start_epoch`` on."""
        self.deem_active = self.model_cfg.deem and epoch >= self.cfg.deem_start_epoch

    def to(self, device: torch.device) -> BDTrackActor:
        self.normalize = self.normalize.to(device)
        return self

    def prepare(
        self, batch: dict[str, torch.Tensor], device: torch.device, generator: torch.Generator | None = None
    ) -> dict[str, torch.Tensor]:
        """Device copy, MBRV blur of the [0, 1] template, normalisation; returns the model's inputs."""
        missing = [k for k in BATCH_KEYS if k not in batch]
        if missing:
            raise KeyError(f"training batch lacks {missing}; it has {sorted(batch)}")
        non_blocking = device.type == "cuda"
        template = batch["template"].to(device, torch.float32, non_blocking=non_blocking)
        search = batch["search"].to(device, torch.float32, non_blocking=non_blocking)
        size = self.model_cfg.template_size, self.model_cfg.search_size
        if template.shape[-2:] != (size[0], size[0]) or search.shape[-2:] != (size[1], size[1]):
            raise ValueError(
                f"batch crops template {tuple(template.shape)} / search {tuple(search.shape)} do not match "
                f"model.template_size={size[0]} / model.search_size={size[1]}"
            )
        inputs = {"template": self.normalize(template), "search": self.normalize(search)}
        if self.cfg.mbrv:
            inputs["template_blurred"] = self.normalize(self.blur(template, generator=generator))
        return inputs

    def forward(self, model: nn.Module, inputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        cfg = self.cfg
        return model(
            inputs["template"],
            inputs["search"],
            inputs.get("template_blurred"),
            deem_active=self.deem_active,
            heads=cfg.supervised_depths,
            gate_grad=cfg.exit_loss == "paper",
            br_every=cfg.br_depths == "every",
        )

    def _task_losses(
        self, outputs: dict[str, torch.Tensor], gt: torch.Tensor, size_known: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(focal, GIoU, L1, IoU per sample) of one head's outputs against the GT boxes. Where
        ``size_known`` is 0 (``DatasetEntry.size_loss`` false) the predicted size is replaced by the true
        one first: that sample's box losses and IoU see its centre only, and the size head no gradient."""
        cfg = self.cfg
        # Re-clamped in fp32: under bf16 autocast the head's clamp at 1 − 1e-4 rounds to 1, and log(1 − p)
        # of the focal loss would be −inf.
        score_map = outputs["score_map"].float().clamp(1e-4, 1 - 1e-4)
        heat = gaussian_heatmap(gt, score_map.shape[-1], cfg.heatmap_min_overlap)
        num_pos = self.reduce_sum(heat.eq(1).sum().float())
        l_cls = focal_loss(score_map, heat, cfg.focal_alpha, cfg.focal_beta, num_pos, self.world_size)
        pred = outputs["pred_boxes"].float()
        if size_known is not None:
            keep = size_known.to(pred.device).bool()[:, None]
            pred = torch.cat([pred[:, :2], torch.where(keep, pred[:, 2:], gt[:, 2:])], dim=1)
        pred_xyxy = box_cxcywh_to_xyxy(pred)
        gt_xyxy = box_xywh_to_xyxy(gt).clamp(0.0, 1.0)
        l_giou, iou = giou_loss(pred_xyxy, gt_xyxy)
        return l_cls, l_giou, l1_loss(pred_xyxy, gt_xyxy), iou

    def compute_losses(
        self, batch: dict[str, torch.Tensor], outputs: dict[str, torch.Tensor]
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The total loss and detached stats (``loss``, ``loss_cls``, ``loss_giou``, ``loss_l1``,
        ``loss_br``, ``loss_spar``, ``loss_exit``, ``loss_budget``, ``iou``, ``exit_layer``,
        ``exit_score``; with deep supervision also ``iou_at_<depth>`` and ``exit_target``, the share of
        oracle targets that say exit)."""
        cfg = self.cfg
        device = outputs["exit_layer"].device
        gt = batch["search_box"].to(device, torch.float32)
        size_known = batch.get("size_supervised")
        stats: dict[str, torch.Tensor] = {}
        if "depth_outputs" in outputs:
            weights = {k: cfg.deep_supervision[k] for k in cfg.supervised_depths}
            total = sum(weights.values())
            per_depth = {k: self._task_losses(outputs["depth_outputs"][k], gt, size_known) for k in weights}
            l_cls, l_giou, l_l1 = (sum(weights[k] * per_depth[k][i] for k in weights) / total for i in range(3))
            ious = {k: v[3] for k, v in per_depth.items()}
            iou = ious[max(ious)]
            stats.update({f"iou_at_{k}": v.mean() for k, v in ious.items()})
        else:
            l_cls, l_giou, l_l1, iou = self._task_losses(outputs, gt, size_known)
            ious = {}
        zero = l_cls.new_zeros(())
        if "template_tokens_blurred_at" in outputs:
            weights = {k: cfg.deep_supervision[k] for k in outputs["template_tokens_blurred_at"]}
            clean, blurred = outputs["template_tokens_at"], outputs["template_tokens_blurred_at"]
            l_br = sum(w * blur_robust_loss(clean[k], blurred[k]) for k, w in weights.items()) / sum(weights.values())
        elif "template_tokens_blurred" in outputs:
            l_br = blur_robust_loss(outputs["template_tokens"], outputs["template_tokens_blurred"])
        else:
            l_br = zero
        l_spar, l_exit, l_budget = zero, zero, zero
        scores = outputs["exit_scores"]
        gated = self.deem_active and scores.shape[1] > 0
        if gated and cfg.exit_loss == "paper":
            l_spar = sparsity_loss(scores, outputs["exit_mask"], cfg.spar_target)
        if gated and cfg.exit_loss == "oracle":
            m = self.model_cfg
            targets = oracle_targets(ious, range(m.n_enf, m.depth), m.depth, cfg.exit_delta)
            l_exit = oracle_exit_loss(scores, targets)
            stats["exit_target"] = targets.mean()
        if gated and cfg.depth_budget > 0:
            m = self.model_cfg
            mean_depth = soft_depth(scores, m.n_enf, m.exit_lambda, m.exit_threshold).mean()
            l_budget = (mean_depth - cfg.depth_budget).clamp_min(0) ** 2
        loss = (
            cfg.cls_weight * l_cls
            + cfg.giou_weight * l_giou
            + cfg.l1_weight * l_l1
            + cfg.br_weight * l_br
            + cfg.spar_weight * l_spar
            + cfg.exit_loss_weight * l_exit
            + cfg.budget_weight * l_budget
        )
        stats.update(
            {
                "loss": loss,
                "loss_cls": l_cls,
                "loss_giou": l_giou,
                "loss_l1": l_l1,
                "loss_br": l_br,
                "loss_spar": l_spar,
                "loss_exit": l_exit,
                "loss_budget": l_budget,
                "iou": iou.mean(),
                "exit_layer": outputs["exit_layer"].float().mean(),
            }
        )
        mask = outputs["exit_mask"]
        if mask.numel():
            stats["exit_score"] = (scores.float() * mask).sum() / mask.sum().clamp_min(1)
        return loss, {k: v.detach() for k, v in stats.items()}
