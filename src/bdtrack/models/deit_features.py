"""A DeiT-tiny that maps one image to a feature map, as distillation trains it and as the correlation
baseline reads it.

The paper's backbone is DeiT-tiny from ImageNet DeiT weights, which do not exist offline. The second
road of the real-video issue pretrains that backbone by distillation from the ImageNet EfficientNet-Lite0
of the PyPI wheel (:mod:`bdtrack.training.distill`). :class:`DeitFeatures` is the student: the blocks of
:mod:`bdtrack.models.vit` (timm's names, so the saved file loads as ``--pretrained`` into every DeiT-tiny
preset), one learned position grid resampled to the input's side, no cls token, and ``head``: a linear
map of the final tokens onto the teacher's 112 channels of stride 16.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from bdtrack.models.vit import Block, PatchEmbed, _init_vit_weights

TEACHER_CHANNELS = 112  # EfficientNet-Lite0's stride-16 features (block 10)


class DeitFeatures(nn.Module):
    """DeiT-tiny as a dense feature extractor: ImageNet-normalised (B, 3, H, W) → (B, C, H/16, W/16).

    Args:
        grid: Side of the learned position grid (16: 256 px inputs); other inputs resample it.
        depth: Number of blocks (12 for DeiT-tiny).
        embed_dim: Token width.
        num_heads: Attention heads.
    """

    def __init__(self, grid: int = 16, depth: int = 12, embed_dim: int = 192, num_heads: int = 3) -> None:
        super().__init__()
        self.grid = grid
        self.patch_embed = PatchEmbed(16, 3, embed_dim)
        self.pos_embed = nn.Parameter(torch.zeros(1, grid * grid, embed_dim))
        self.blocks = nn.ModuleList(Block(embed_dim, num_heads) for _ in range(depth))
        self.norm = nn.LayerNorm(embed_dim, eps=1e-6)
        self.head = nn.Linear(embed_dim, TEACHER_CHANNELS)
        self.apply(_init_vit_weights)
        nn.init.trunc_normal_(self.pos_embed, std=0.02)

    def pos_for(self, side: int) -> torch.Tensor:
        """The position embeddings of a ``side`` × ``side`` token grid."""
        if side == self.grid:
            return self.pos_embed
        d = self.pos_embed.shape[-1]
        img = self.pos_embed.reshape(1, self.grid, self.grid, d).permute(0, 3, 1, 2)
        img = F.interpolate(img, size=(side, side), mode="bicubic", align_corners=False)
        return img.permute(0, 2, 3, 1).reshape(1, side * side, d)

    def tokens(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, d) final normed tokens of a square input."""
        if x.shape[-1] != x.shape[-2] or x.shape[-1] % 16:
            raise ValueError(f"input of {tuple(x.shape[-2:])} px: DeitFeatures takes squares of a multiple of 16")
        t = self.patch_embed(x) + self.pos_for(x.shape[-1] // 16)
        for block in self.blocks:
            t = block(t)
        return self.norm(t)

    def forward(self, x: torch.Tensor, project: bool = True) -> torch.Tensor:
        """(B, C, n, n): the teacher-space features (``project``) or the raw tokens as a map."""
        t = self.tokens(x)
        if project:
            t = self.head(t)
        b, n, c = t.shape
        side = math.isqrt(n)
        return t.transpose(1, 2).reshape(b, c, side, side)

    def timm_state_dict(self) -> dict[str, torch.Tensor]:
        """Weights under timm's DeiT names (``pos_embed`` as a grid without prefix tokens, ``head`` the
        distillation head, which the tracker's loader ignores)."""
        return {k: v.detach().clone().contiguous() for k, v in self.state_dict().items()}

    @classmethod
    def from_file(cls, path: str | Path) -> DeitFeatures:
        """A student from a file that :func:`bdtrack.training.distill.distill` wrote."""
        from bdtrack.models.pretrained import PretrainedError, read_pretrained

        state = read_pretrained(path)
        if "pos_embed" not in state or "head.weight" not in state:
            raise PretrainedError(
                f"{str(path)!r} is not a distilled DeiT-tiny (no pos_embed / head.weight): "
                "write one with `bdtrack distill`"
            )
        n = state["pos_embed"].shape[1]
        grid = math.isqrt(n)
        if grid * grid != n:
            raise PretrainedError(f"{str(path)!r}: pos_embed has {n} entries, not a square grid")
        depth = 1 + max(int(k.split(".")[1]) for k in state if k.startswith("blocks."))
        net = cls(grid=grid, depth=depth, embed_dim=state["pos_embed"].shape[-1])
        missing, unexpected = net.load_state_dict(state, strict=False)
        if missing or unexpected:
            raise PretrainedError(f"{str(path)!r}: missing {missing[:4]}, unexpected {unexpected[:4]}")
        return net
