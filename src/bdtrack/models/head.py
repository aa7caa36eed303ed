"""OSTrack's center head and its box decoding (the paper's §3.4).

Three towers (ctr, offset, size) of conv3×3+BN+ReLU 192→256→128→64→32, each closed by a 1×1 conv to
1 / 2 / 2 channels. Parameter names match OSTrack's ``box_head`` (``conv1_ctr.0``, ``conv5_size``, …).
"""

from __future__ import annotations

import torch
from torch import nn


def _conv_bn_relu(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class CenterHead(nn.Module):
    """Score, size and offset maps from the search feature map.

    Args:
        in_channels: Token width d.
        channels: Width of the first conv of each tower (256 in OSTrack/AVTrack).
        feat_size: Side of the feature map (16).
    """

    def __init__(self, in_channels: int = 192, channels: int = 256, feat_size: int = 16) -> None:
        super().__init__()
        self.feat_size = feat_size
        widths = [in_channels, channels, channels // 2, channels // 4, channels // 8]
        for branch, out in (("ctr", 1), ("offset", 2), ("size", 2)):
            for i in range(4):
                setattr(self, f"conv{i + 1}_{branch}", _conv_bn_relu(widths[i], widths[i + 1]))
            setattr(self, f"conv5_{branch}", nn.Conv2d(widths[4], out, 1))
        for p in self.parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)

    def _tower(self, x: torch.Tensor, branch: str) -> torch.Tensor:
        for i in range(1, 6):
            x = getattr(self, f"conv{i}_{branch}")(x)
        return x

    def forward(self, feat: torch.Tensor) -> dict[str, torch.Tensor]:
        """Maps from a (B, d, H, W) feature map.

        Returns:
            ``score_map`` (B,1,H,W) and ``size_map`` (B,2,H,W) as sigmoids clamped to [1e-4, 1 − 1e-4];
            ``offset_map`` (B,2,H,W) raw.
        """
        score = self._tower(feat, "ctr").sigmoid().clamp(1e-4, 1 - 1e-4)
        size = self._tower(feat, "size").sigmoid().clamp(1e-4, 1 - 1e-4)
        offset = self._tower(feat, "offset")
        return {"score_map": score, "size_map": size, "offset_map": offset}


def decode_boxes(
    score_map: torch.Tensor, size_map: torch.Tensor, offset_map: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Box at the argmax cell: ((x + off_x)/W, (y + off_y)/H, w, h), normalised (cx, cy, w, h).

    Returns:
        Boxes (B, 4) and the score at the chosen cell (B,).
    """
    b, _, h, w = score_map.shape
    best, idx = score_map.flatten(1).max(dim=1)
    iy = torch.div(idx, w, rounding_mode="floor")
    ix = idx % w
    gather = idx.view(b, 1, 1).expand(b, 2, 1)
    size = size_map.flatten(2).gather(2, gather).squeeze(2)
    offset = offset_map.flatten(2).gather(2, gather).squeeze(2)
    cx = (ix.to(offset.dtype) + offset[:, 0]) / w
    cy = (iy.to(offset.dtype) + offset[:, 1]) / h
    return torch.stack([cx, cy, size[:, 0], size[:, 1]], dim=1), best


def hann_window(size: int) -> torch.Tensor:
    """Centred 2-D Hann window: outer product of 0.5·(1 − cos(2πk/(size+1))), k = 1..size."""
    k = torch.arange(1, size + 1, dtype=torch.float64)
    w = 0.5 * (1 - torch.cos(2 * torch.pi * k / (size + 1)))
    return torch.outer(w, w).to(torch.float32)
