"""The BDTrack network: ViT backbone with exit gates, and the center head.

The forward runs in stages so that an exporter can run each on its own:

* :meth:`BDTrackNet.stem`: patch embedding, position embeddings and the first ``n_enf`` blocks;
* :meth:`BDTrackNet.exit_score` and :meth:`BDTrackNet.run_block`: the gate of one later block, then the
  block itself;
* :meth:`BDTrackNet.head`: final norm, the search tokens as a 16×16 map, the center head.

Exit policies: ``dynamic`` (the DEEM rule), ``full`` (never exit) and ``fixed:k`` (run exactly k
blocks). In a batch every sample exits on its own: an exited sample keeps its tokens and later blocks
are applied only to the samples still running (training uses the same hard rule). When no sample is
left running, the loop stops, so at batch 1 a skipped block costs nothing.
"""

from __future__ import annotations

import torch
from torch import nn

from bdtrack.config import ModelConfig, parse_exit_policy
from bdtrack.models.exits import ExitGate, exit_update
from bdtrack.models.head import CenterHead, decode_boxes
from bdtrack.models.vit import ViTBackbone


class BDTrackNet(nn.Module):
    """Single-stream ViT tracker with a dynamic early exit.

    Args:
        cfg: The model config.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone = ViTBackbone(cfg)
        self.exit_gates = (
            nn.ModuleDict({str(b): ExitGate(cfg.num_tokens) for b in range(cfg.n_enf, cfg.depth)}) if cfg.deem else None
        )
        self.box_head = CenterHead(cfg.embed_dim, cfg.head_channels, cfg.feat_size)

    # ---------------------------------------------------------------- stages
    @property
    def gated_blocks(self) -> range:
        """0-based indices of the blocks that have an exit gate."""
        return range(self.cfg.n_enf, self.cfg.depth) if self.exit_gates is not None else range(0)

    def stem(self, template: torch.Tensor, search: torch.Tensor) -> torch.Tensor:
        """Embedding and the first ``n_enf`` blocks: (B,3,Hz,Wz), (B,3,Hx,Wx) → (B, K, d)."""
        x = self.backbone.embed(template, search)
        for blk in self.backbone.blocks[: self.cfg.n_enf]:
            x = blk(x)
        return x

    def exit_score(self, block: int, tokens: torch.Tensor) -> torch.Tensor:
        """Exit score e (B,) of the gate in front of ``block``, from the tokens that block would read."""
        assert self.exit_gates is not None, "this model was built without DEEM"
        return self.exit_gates[str(block)](tokens)

    def run_block(self, block: int, tokens: torch.Tensor) -> torch.Tensor:
        return self.backbone.blocks[block](tokens)

    def head(self, tokens: torch.Tensor) -> dict[str, torch.Tensor]:
        """Final norm, search tokens → (B, d, 16, 16), center-head maps."""
        x = self.backbone.norm(tokens)
        s = x[:, self.cfg.num_template_tokens :]
        f = self.cfg.feat_size
        feat = s.transpose(1, 2).reshape(s.shape[0], s.shape[2], f, f)
        return self.box_head(feat)

    # ---------------------------------------------------------------- forward
    def forward_tokens(
        self,
        template: torch.Tensor,
        search: torch.Tensor,
        policy: str = "dynamic",
        exec_blocks: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Runs the backbone under an exit policy.

        Args:
            template: Normalised template crops (B, 3, 128, 128).
            search: Normalised search crops (B, 3, 256, 256).
            policy: ``dynamic``, ``full`` or ``fixed:k``.
            exec_blocks: Optional (B,) block counts that override the policy per sample (the blurred
                pass of MBRV follows the clean pass's exits this way).

        Returns:
            ``tokens`` (B, K, d) at each sample's exit, before the final norm; ``exit_scores`` (B, G)
            and ``exit_mask`` (B, G) for the G gated blocks (mask: the gate was examined);
            ``exit_layer`` (B,) the number of blocks each sample ran.
        """
        cfg = self.cfg
        kind, k = parse_exit_policy(policy)
        if kind == "dynamic" and self.exit_gates is None:
            kind = "full"
        b = template.shape[0]
        device = template.device
        gated = list(self.gated_blocks)
        exit_scores = template.new_zeros((b, len(gated)))
        exit_mask = torch.zeros((b, len(gated)), dtype=torch.bool, device=device)
        if exec_blocks is not None:
            limit = exec_blocks.to(device=device, dtype=torch.long)
        elif kind == "fixed":
            limit = torch.full((b,), min(k, cfg.depth), dtype=torch.long, device=device)
        else:
            limit = torch.full((b,), cfg.depth, dtype=torch.long, device=device)
        use_rule = kind == "dynamic" and exec_blocks is None

        x = self.backbone.embed(template, search)
        executed = torch.zeros(b, dtype=torch.long, device=device)
        q = template.new_zeros(b)
        active = torch.ones(b, dtype=torch.bool, device=device)
        for blk_idx, blk in enumerate(self.backbone.blocks):
            active = active & (limit > blk_idx)
            gate_pos = blk_idx - cfg.n_enf
            if self.exit_gates is not None and gate_pos >= 0 and bool(active.any()):
                # Gates are evaluated for the samples still running, as the exit rule would see them.
                rows = active.nonzero(as_tuple=True)[0]
                e = self.exit_gates[str(blk_idx)](x[rows, :, :1] if b > 1 else x)  # the gate reads channel 0 only
                exit_scores = exit_scores.index_put((rows, torch.full_like(rows, gate_pos)), e.to(exit_scores.dtype))
                exit_mask[rows, gate_pos] = True
                if use_rule:
                    q_rows, leave = exit_update(q[rows], e, cfg.exit_lambda, cfg.exit_threshold)
                    q = q.index_put((rows,), q_rows.detach())
                    active = active.index_put((rows[leave],), torch.zeros_like(rows[leave], dtype=torch.bool))
            if not bool(active.any()):
                break
            if bool(active.all()):
                x = blk(x)
            else:
                rows = active.nonzero(as_tuple=True)[0]
                x = x.index_put((rows,), blk(x[rows]))
            executed = executed + active.long()
        return {"tokens": x, "exit_scores": exit_scores, "exit_mask": exit_mask, "exit_layer": executed}

    def forward(
        self,
        template: torch.Tensor,
        search: torch.Tensor,
        policy: str = "dynamic",
        exec_blocks: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Full forward: backbone under ``policy``, head, decoded boxes.

        Returns:
            Everything of :meth:`forward_tokens`, plus ``template_tokens`` (B, K_z, d) at the exit
            depth, ``score_map``, ``size_map``, ``offset_map``, ``pred_boxes`` (B, 4) normalised
            (cx, cy, w, h) at the argmax of the raw score map, and ``score`` (B,) there.
        """
        out = self.forward_tokens(template, search, policy, exec_blocks)
        out["template_tokens"] = out["tokens"][:, : self.cfg.num_template_tokens]
        out.update(self.head(out["tokens"]))
        out["pred_boxes"], out["score"] = decode_boxes(out["score_map"], out["size_map"], out["offset_map"])
        return out
