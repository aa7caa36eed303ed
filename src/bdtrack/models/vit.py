"""A plain pre-norm ViT written for tracking, with timm's parameter names.

Template and search crops share one patch embedding, get their own learned position embeddings and are
concatenated as ``[Z ; X]`` (no cls token). Blocks are exposed one by one so that the exit logic in
:mod:`bdtrack.models.bdtrack` can run as many as it decides. Names follow timm's ``VisionTransformer``
(``patch_embed.proj``, ``blocks.{i}.norm1``, ``.attn.qkv``, ``.attn.proj``, ``.norm2``, ``.mlp.fc1``,
``.mlp.fc2``, ``norm``), so DeiT/ViT ImageNet checkpoints load without renaming.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from bdtrack.config import ModelConfig


class PatchEmbed(nn.Module):
    """Conv2d(3, d, p, stride p), flattened to tokens; accepts any input side divisible by p."""

    def __init__(self, patch_size: int = 16, in_chans: int = 3, embed_dim: int = 192) -> None:
        super().__init__()
        self.patch_size = patch_size
        self.proj = nn.Conv2d(in_chans, embed_dim, kernel_size=patch_size, stride=patch_size)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x).flatten(2).transpose(1, 2)


class Attention(nn.Module):
    """Multi-head self-attention.

    Args:
        dim: Token width.
        num_heads: Number of heads.
        qkv_bias: Bias on the qkv projection.
        quirk: Reproduce the non-fused path of timm 0.9 under torch < 2 that AVTrack was trained with
            (``attn + 0.1·attn²`` after the softmax). Off for BDTrack.
    """

    def __init__(self, dim: int, num_heads: int = 3, qkv_bias: bool = True, quirk: bool = False) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.head_dim = dim // num_heads
        self.scale = self.head_dim**-0.5
        self.quirk = quirk
        self.qkv = nn.Linear(dim, dim * 3, bias=qkv_bias)
        self.proj = nn.Linear(dim, dim)
        self.ce_scores = QueryWeights()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.attend(x)[0]

    def attend(self, x: torch.Tensor, queries: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The attention output, and with ``queries`` (token indices) the softmax weights (B, heads,
        len(queries), N) of those queries over every token, computed again beside the fused attention
        (without ``quirk``'s ``0.1·attn²`` term)."""
        b, n, c = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.num_heads, self.head_dim).permute(2, 0, 3, 1, 4)
        q, k, v = qkv.unbind(0)
        if self.quirk:
            attn = (q * self.scale) @ k.transpose(-2, -1)
            attn = attn.softmax(dim=-1)
            attn = attn + 0.1 * attn**2
            x = attn @ v
        else:
            x = F.scaled_dot_product_attention(q, k, v)
        weights = None if queries is None else self.ce_scores(q[:, :, queries] * self.scale, k)
        return self.proj(x.transpose(1, 2).reshape(b, n, c)), weights


class QueryWeights(nn.Module):
    """softmax(q·kᵀ) of a few scaled queries: candidate elimination's scores. A module of its own (no
    weights) so that exported graphs name its nodes ``ce_scores`` and int8 quantisation leaves them float:
    they decide which tokens are dropped, as the gates decide the exits."""

    def forward(self, q: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        return (q @ k.transpose(-2, -1)).softmax(dim=-1)


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class DropPath(nn.Module):
    """Stochastic depth per sample (identity at inference or with rate 0)."""

    def __init__(self, rate: float = 0.0) -> None:
        super().__init__()
        self.rate = rate

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.rate == 0.0 or not self.training:
            return x
        keep = 1.0 - self.rate
        mask = x.new_empty((x.shape[0],) + (1,) * (x.ndim - 1)).bernoulli_(keep)
        return x * mask / keep


class Block(nn.Module):
    """Pre-norm Transformer block: x + attn(norm1(x)), then x + mlp(norm2(x))."""

    def __init__(
        self,
        dim: int,
        num_heads: int,
        mlp_ratio: float = 4.0,
        qkv_bias: bool = True,
        eps: float = 1e-6,
        drop_path: float = 0.0,
        quirk: bool = False,
    ) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=eps)
        self.attn = Attention(dim, num_heads, qkv_bias, quirk)
        self.norm2 = nn.LayerNorm(dim, eps=eps)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))
        self.drop_path = DropPath(drop_path)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.drop_path(self.attn(self.norm1(x)))
        return self.feed_forward(x)

    def attend(self, x: torch.Tensor, queries: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The first half, x + attn(norm1(x)), and the attention weights of ``queries`` (see
        :meth:`Attention.attend`); :meth:`feed_forward` is the second half."""
        out, weights = self.attn.attend(self.norm1(x), queries)
        assert weights is not None
        return x + self.drop_path(out), weights

    def feed_forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.drop_path(self.mlp(self.norm2(x)))


class ViTBackbone(nn.Module):
    """Shared patch embedding, template/search position embeddings, blocks and the final norm.

    The backbone does not loop over its blocks itself: :class:`bdtrack.models.bdtrack.BDTrackNet`
    decides how many run. ``embed`` gives the initial ``[Z ; X]`` tokens.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        d = cfg.embed_dim
        self.cfg = cfg
        if cfg.stem == "efficientnet_lite0":
            from bdtrack.models.efficientnet import LitePatchEmbed

            self.patch_embed: nn.Module = LitePatchEmbed(cfg.patch_size, d, cfg.stem_frozen)
        else:
            self.patch_embed = PatchEmbed(cfg.patch_size, 3, d)
        self.pos_embed_z = nn.Parameter(torch.zeros(1, cfg.num_template_tokens, d))
        self.pos_embed_x = nn.Parameter(torch.zeros(1, cfg.num_search_tokens, d))
        rates = torch.linspace(0, cfg.drop_path, cfg.depth).tolist()
        self.blocks = nn.ModuleList(
            Block(d, cfg.num_heads, cfg.mlp_ratio, cfg.qkv_bias, cfg.ln_eps, rates[i], cfg.attention == "avtrack_quirk")
            for i in range(cfg.depth)
        )
        self.norm = nn.LayerNorm(d, eps=cfg.ln_eps)
        self.apply(_init_vit_weights)
        if cfg.stem == "efficientnet_lite0":
            # The ViT init above touched the CNN's convolutions: put its ImageNet weights back.
            self.patch_embed.cnn.load_lite0()

    def embed(self, template: torch.Tensor, search: torch.Tensor) -> torch.Tensor:
        """Tokens t⁰ = [E(Z) + pos_z ; E(X) + pos_x], shape (B, K_z + K_x, d)."""
        z = self.patch_embed(template) + self.pos_embed_z
        x = self.patch_embed(search) + self.pos_embed_x
        return torch.cat([z, x], dim=1)


def _init_vit_weights(m: nn.Module) -> None:
    """timm's ViT init: truncated-normal (std .02) Linear weights, zero biases, unit LayerNorms."""
    if isinstance(m, nn.Linear):
        nn.init.trunc_normal_(m.weight, std=0.02)
        if m.bias is not None:
            nn.init.zeros_(m.bias)
    elif isinstance(m, nn.LayerNorm):
        nn.init.ones_(m.weight)
        nn.init.zeros_(m.bias)
    elif isinstance(m, nn.Conv2d):
        # timm's lecun-normal-like default for the patch projection.
        fan_in = m.in_channels * m.kernel_size[0] * m.kernel_size[1]
        nn.init.trunc_normal_(m.weight, std=math.sqrt(1.0 / fan_in))
        if m.bias is not None:
            nn.init.zeros_(m.bias)
