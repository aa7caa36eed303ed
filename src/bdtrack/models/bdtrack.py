"""The BDTrack network: ViT backbone with exit gates, and the center head.

The forward runs in stages so that an exporter can run each on its own:

* the patch embedding with position embeddings (``backbone.embed``) and the first ``n_enf`` blocks, which
  run on every frame (:meth:`BDTrackNet.tokens_by_depth` gives the tokens after them);
* :meth:`BDTrackNet.exit_score` and :meth:`BDTrackNet.run_block`: the gate of one later block, then the
  block itself;
* :meth:`BDTrackNet.head`: final norm, the search tokens as a 16×16 map, the center head.

With candidate elimination (``model.ce_blocks``, OSTrack-CE) :meth:`BDTrackNet.step` runs a block instead
of :meth:`~BDTrackNet.run_block`: it takes and returns the indices of the search tokens still running
besides the tokens, which stay at every position (a dropped token keeps the features it had when dropped),
so that the gates, the head and everything that reads tokens see the same shapes as without it.

Exit policies: ``dynamic`` (the DEEM rule), ``full`` (never exit), ``fixed:k`` (run exactly k
blocks), and two policies that need no gates but run the head at every depth from ``n_enf`` on to
decide: ``patience:t`` (PABEE: exit once the argmax cell of the score map has stayed the same for t
consecutive depths) and ``confidence:s`` (exit once the score map's peak reaches s). In a batch every
sample exits on its own: an exited sample keeps its tokens and later blocks are applied only to the
samples still running. When no sample is left running, the loop stops, so at batch 1 a skipped block
costs nothing. ``head_calls`` counts the head evaluations of each sample: 1 for the gate policies, one
per check (the last check's maps are the answer) for patience and confidence, whose cost is
``exit_layer`` blocks plus ``head_calls`` heads.

Training with deep supervision uses :meth:`BDTrackNet.forward_deep` instead: every block for every
sample, the head at each supervised depth, every gate evaluated.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from bdtrack.config import DYNAMIC, ExitPolicy, ModelConfig, parse_exit_policy
from bdtrack.models.exits import ExitGate, exit_update, rule_depths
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
        # Candidate elimination's queries: the template's centre tokens (not saved with the weights).
        self.register_buffer("ce_queries", template_centre(cfg.template_size // cfg.patch_size), persistent=False)
        # TrackConfig values that came with the weights (stored as their ``track_config`` metadata, chosen on
        # validation data by ``bdtrack calibrate --states``); bdtrack.config.track_config applies them.
        self.track_defaults: dict[str, Any] = {}

    # ---------------------------------------------------------------- stages
    @property
    def gated_blocks(self) -> range:
        """0-based indices of the blocks that have an exit gate."""
        return range(self.cfg.n_enf, self.cfg.depth) if self.exit_gates is not None else range(0)

    def exit_score(self, block: int, tokens: torch.Tensor) -> torch.Tensor:
        """Exit score e (B,) of the gate in front of ``block``, from the tokens that block would read."""
        assert self.exit_gates is not None, "this model was built without DEEM"
        return self.exit_gates[str(block)](tokens)

    def run_block(self, block: int, tokens: torch.Tensor) -> torch.Tensor:
        """One block on every token (a model without candidate elimination; else :meth:`step`)."""
        return self.backbone.blocks[block](tokens)

    @property
    def eliminates(self) -> bool:
        """Whether search tokens are dropped on the way (``model.ce_blocks``)."""
        return bool(self.cfg.ce_blocks)

    def every_search_token(self, batch: int, device: torch.device) -> torch.Tensor:
        """``keep`` while nothing was dropped: (batch, num_search_tokens) indices 0 … n − 1."""
        return torch.arange(self.cfg.num_search_tokens, device=device).expand(batch, -1)

    def step(
        self, block: int, tokens: torch.Tensor, keep: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """One block under candidate elimination.

        Args:
            tokens: (B, K, d) at every position: the running ones and those dropped earlier, which keep
                the features they had when dropped.
            keep: (B, n) ascending indices of the search tokens still running; None: all of them.

        Returns:
            The tokens after the block at every position, and the running search tokens after it (None
            while all run). Without ``model.ce_blocks`` this is ``(run_block(block, tokens), None)``.
        """
        blk = self.backbone.blocks[block]
        eliminate = block + 1 in self.cfg.ce_blocks
        if keep is None and not eliminate:
            return blk(tokens), None
        kz = self.cfg.num_template_tokens
        if keep is None:
            keep = self.every_search_token(tokens.shape[0], tokens.device)
        positions = _positions(keep, kz)
        running = _take(tokens, positions)
        if eliminate:
            running, weights = blk.attend(running, self.ce_queries)
            tokens = _put(tokens, positions, running)  # what the dropped tokens keep
            # OSTrack-CE's score: the attention of the template centre to each search token, over heads
            # and centre tokens; the best ceil(ratio * n) stay, in their raster order.
            score = weights[..., kz:].mean(dim=(1, 2))
            n = math.ceil(self.cfg.ce_keep_ratio * keep.shape[1])
            chosen = score.topk(n, dim=1).indices.sort(dim=1).values
            running = _take(running, _positions(chosen, kz))
            keep = keep.gather(1, chosen)
            running = blk.feed_forward(running)
        else:
            running = blk(running)
        return _put(tokens, _positions(keep, kz), running), keep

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
        policy: ExitPolicy | str = DYNAMIC,
        exec_blocks: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Runs the backbone under an exit policy.

        Args:
            template: Normalised template crops (B, 3, 128, 128).
            search: Normalised search crops (B, 3, 256, 256).
            policy: An exit policy (:class:`~bdtrack.config.ExitPolicy`; text is parsed, which callers on the
                per-frame path avoid by passing the parsed value).
            exec_blocks: Optional (B,) block counts that override the policy per sample (the blurred
                pass of MBRV follows the clean pass's exits this way).

        Returns:
            ``tokens`` (B, K, d) at each sample's exit, before the final norm; ``exit_scores`` (B, G)
            and ``exit_mask`` (B, G) for the G gated blocks (mask: the gate was examined);
            ``exit_layer`` (B,) the number of blocks each sample ran; ``head_calls`` (B,) the head
            evaluations the policy costs (the final one included). Patience and confidence also return
            ``head_maps``, the head's maps at each sample's exit (so the head need not run again).
        """
        cfg = self.cfg
        kind, k = parse_exit_policy(policy).on_network(self.exit_gates is not None)
        b = template.shape[0]
        device = template.device
        gated = list(self.gated_blocks)
        exit_scores = template.new_zeros((b, len(gated)))
        exit_mask = torch.zeros((b, len(gated)), dtype=torch.bool, device=device)
        if exec_blocks is not None:
            limit = exec_blocks.to(device=device, dtype=torch.long)
        elif kind == "fixed":
            limit = torch.full((b,), min(int(k), cfg.depth), dtype=torch.long, device=device)
        else:
            limit = torch.full((b,), cfg.depth, dtype=torch.long, device=device)
        use_rule = kind == "dynamic" and exec_blocks is None
        checks = kind in ("patience", "confidence") and exec_blocks is None
        checker = _HeadChecks(kind, k, b, device) if checks else None

        x = self.backbone.embed(template, search)
        keep = None  # the running search tokens under candidate elimination (None: all)
        executed = torch.zeros(b, dtype=torch.long, device=device)
        q = template.new_zeros(b)
        active = torch.ones(b, dtype=torch.bool, device=device)
        for blk_idx in range(cfg.depth):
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
            if checker is not None and gate_pos >= 0 and bool(active.any()):
                rows = active.nonzero(as_tuple=True)[0]
                leave = checker.check(rows, self.head(x[rows] if b > 1 else x))
                active = active.index_put((rows[leave],), torch.zeros_like(rows[leave], dtype=torch.bool))
            if not bool(active.any()):
                break
            if bool(active.all()):
                x, keep = self.step(blk_idx, x, keep)
            else:
                rows = active.nonzero(as_tuple=True)[0]
                x_rows, keep_rows = self.step(blk_idx, x[rows], None if keep is None else keep[rows])
                x = x.index_put((rows,), x_rows)
                if keep_rows is not None:
                    # Exited rows no longer read theirs: they get any indices of the new width.
                    keep = self.every_search_token(b, device) if keep is None else keep
                    keep = keep[:, : keep_rows.shape[1]].index_put((rows,), keep_rows)
            executed = executed + active.long()
        out = {"tokens": x, "exit_scores": exit_scores, "exit_mask": exit_mask, "exit_layer": executed}
        if checker is not None:
            out["head_maps"] = checker.finish(x, self.head)
            out["head_calls"] = checker.calls
        else:
            out["head_calls"] = torch.ones(b, dtype=torch.long, device=device)
        return out

    def forward(
        self,
        template: torch.Tensor,
        search: torch.Tensor,
        policy: ExitPolicy | str = DYNAMIC,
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
        out.update(out.pop("head_maps", None) or self.head(out["tokens"]))
        out["pred_boxes"], out["score"] = decode_boxes(out["score_map"], out["size_map"], out["offset_map"])
        return out

    # ---------------------------------------------------------------- training with every depth
    def tokens_by_depth(
        self, template: torch.Tensor, search: torch.Tensor, last: int | None = None
    ) -> list[torch.Tensor]:
        """Tokens after 0, 1, …, ``last`` blocks (default: depth) for every sample, no exit: item j has run j blocks."""
        last = self.cfg.depth if last is None else last
        x = self.backbone.embed(template, search)
        tokens = [x]
        keep = None
        for b in range(last):
            x, keep = self.step(b, x, keep)
            tokens.append(x)
        return tokens

    def forward_deep(
        self, template: torch.Tensor, search: torch.Tensor, heads: Sequence[int], gate_grad: bool = True
    ) -> dict:
        """The training forward of deep supervision: every block for every sample, the head at each depth
        in ``heads``, every gate evaluated on every sample.

        Args:
            heads: Depths (blocks run) at which the shared final norm and head are applied.
            gate_grad: False detaches the gates' input, so that a loss on the exit scores trains the gates
                and leaves the features alone.

        Returns:
            ``depth_outputs``: {depth: {score_map, size_map, offset_map, pred_boxes, score}};
            ``depth_tokens``: the list of :meth:`tokens_by_depth`; ``tokens`` at full depth;
            ``exit_scores`` (B, G) of every gate; ``exit_layer`` (B,) and ``exit_mask`` (B, G): the depth
            the DEEM rule would choose from these scores and the gates it would examine (detached).
        """
        cfg = self.cfg
        bad = [k for k in heads if not 1 <= k <= cfg.depth]
        if bad:
            raise ValueError(f"deep-supervision depths {bad} lie outside [1, depth={cfg.depth}]")
        tokens = self.tokens_by_depth(template, search)
        b = template.shape[0]
        gated = list(self.gated_blocks)
        if gated:
            scores = [
                self.exit_score(g, tokens[g][:, :, :1] if gate_grad else tokens[g][:, :, :1].detach()) for g in gated
            ]
            exit_scores = torch.stack(scores, dim=1)
        else:
            exit_scores = template.new_zeros((b, 0))
        exit_layer, exit_mask = rule_depths(
            exit_scores.detach().float(), cfg.n_enf, cfg.depth, cfg.exit_lambda, cfg.exit_threshold
        )
        depth_outputs = {}
        for k in sorted(set(heads)):
            maps = self.head(tokens[k])
            maps["pred_boxes"], maps["score"] = decode_boxes(maps["score_map"], maps["size_map"], maps["offset_map"])
            depth_outputs[k] = maps
        return {
            "depth_outputs": depth_outputs,
            "depth_tokens": tokens,
            "tokens": tokens[-1],
            "exit_scores": exit_scores,
            "exit_mask": exit_mask,
            "exit_layer": exit_layer,
        }


def template_centre(side: int) -> torch.Tensor:
    """Indices of the centre tokens of a side×side template grid: the middle 2×2 (even side) or 1 (odd)."""
    lo, hi = (side - 1) // 2, side // 2
    rows = range(lo, hi + 1)
    return torch.tensor([r * side + c for r in rows for c in rows], dtype=torch.long)


def _positions(keep: torch.Tensor, kz: int) -> torch.Tensor:
    """Token positions (B, kz + n) of the template and of the search tokens ``keep``."""
    z = torch.arange(kz, device=keep.device).expand(keep.shape[0], -1)
    return torch.cat([z, keep + kz], dim=1)


def _take(tokens: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
    return tokens.gather(1, positions.unsqueeze(-1).expand(-1, -1, tokens.shape[-1]))


def _put(tokens: torch.Tensor, positions: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    return tokens.scatter(1, positions.unsqueeze(-1).expand(-1, -1, tokens.shape[-1]), values)


class _HeadChecks:
    """The per-depth decisions of the patience and confidence policies, and the maps they exit with."""

    def __init__(self, kind: str, param: int | float | None, b: int, device: torch.device) -> None:
        self.kind = kind
        self.param = param
        self.calls = torch.zeros(b, dtype=torch.long, device=device)
        self.last_cell = torch.full((b,), -1, dtype=torch.long, device=device)
        self.same = torch.zeros(b, dtype=torch.long, device=device)
        self.maps: dict[str, torch.Tensor] | None = None
        self.done = torch.zeros(b, dtype=torch.bool, device=device)

    def check(self, rows: torch.Tensor, maps: dict[str, torch.Tensor]) -> torch.Tensor:
        """Records one head evaluation of ``rows``; returns which of them exit here (bool per row)."""
        self.calls[rows] += 1
        flat = maps["score_map"].flatten(1).float()
        if self.kind == "patience":
            cell = flat.argmax(dim=1)
            same = torch.where(cell == self.last_cell[rows], self.same[rows] + 1, torch.zeros_like(cell))
            self.same[rows] = same
            self.last_cell[rows] = cell
            leave = same >= int(self.param)
        else:
            leave = flat.max(dim=1).values >= float(self.param)
        self._store(rows[leave], {k: v[leave] for k, v in maps.items()})
        return leave

    def _store(self, rows: torch.Tensor, maps: dict[str, torch.Tensor]) -> None:
        if self.maps is None:
            n = self.calls.shape[0]
            self.maps = {k: v.new_zeros((n, *v.shape[1:])) for k, v in maps.items()}
        for k, v in maps.items():
            self.maps[k] = self.maps[k].index_put((rows,), v.to(self.maps[k].dtype))
        self.done[rows] = True

    def finish(self, tokens: torch.Tensor, head) -> dict[str, torch.Tensor]:
        """The maps at exit: those of the exiting checks, the head at full depth for the others."""
        rest = (~self.done).nonzero(as_tuple=True)[0]
        if len(rest):
            self.calls[rest] += 1
            self._store(rest, head(tokens[rest]))
        assert self.maps is not None
        return self.maps
