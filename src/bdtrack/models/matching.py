"""A head trained on similarities, not on appearance: the matching head over frozen ImageNet features.

Session 9 measured why the bundled hybrid fails on real footage: its frozen ImageNet stem transfers,
the blocks and head trained on synthetic scenes do not (docs/training.md). This head never sees the
features themselves. Its input is a stack of cosine-similarity maps between the template's target and
the search crop, all computed on the frozen EfficientNet-Lite0 stride-8 map:

* ``parts × parts`` maps: each the similarity of one part of the target (a cell of a ``parts`` grid laid
  over the template box, bilinearly sampled) with every search cell. Where the parts land says where the
  target's corners are, so the size can be read from their geometry;
* one map of the whole target: the correlation baseline's kernel (:mod:`bdtrack.tracking.correlation`),
  the cells that cover the target, cosine-correlated over the search map;
* two constant maps, the log width and height of the previous box in cells over the size of a target at
  the search factor (8 cells for 256-px crops at factor 4): the head predicts size changes relative to it.

A few dilated convolutions (receptive field 31 cells, the crop's width) turn them into a score map, a
sub-cell offset and a log size change per cell. Similarity maps look alike on synthetic and real footage
far more than features do, which is the bet: a few tens of thousands of parameters trained on synthetic
pairs that measure scale without learning what targets look like.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from bdtrack.tracking.correlation import cell_centred, centre_kernel, cosine_response

REF_CELLS = 8.0  # a target's side in cells at the search factor 4 and a 256-px crop at stride 8


def part_descriptors(template: torch.Tensor, boxes: torch.Tensor, parts: int) -> torch.Tensor:
    """(B, parts², C) unit-norm features of the parts of each template box.

    Args:
        template: (B, C, h, w) template features.
        boxes: (B, 4) normalised (x1, y1, w, h) template boxes.
        parts: Side of the grid laid over each box.
    """
    steps = (torch.arange(parts, dtype=template.dtype, device=template.device) + 0.5) / parts
    x = boxes[:, 0:1] + steps[None] * boxes[:, 2:3]  # (B, parts)
    y = boxes[:, 1:2] + steps[None] * boxes[:, 3:4]
    gx = (2 * x - 1)[:, None, :].expand(-1, parts, -1)
    gy = (2 * y - 1)[:, :, None].expand(-1, -1, parts)
    grid = torch.stack([gx, gy], dim=-1)  # (B, parts, parts, 2)
    d = F.grid_sample(template, grid, mode="bilinear", align_corners=False)  # (B, C, parts, parts)
    return F.normalize(d.flatten(2).transpose(1, 2), dim=-1)


def part_maps(search: torch.Tensor, descriptors: torch.Tensor) -> torch.Tensor:
    """(B, P, H, W) cosine similarity of each part descriptor with each search cell."""
    s = F.normalize(search, dim=1)
    return torch.einsum("bpc,bchw->bphw", descriptors, s)


def scaled_kernel(template: torch.Tensor, w_cells: float, h_cells: float, scale: float = 1.0) -> torch.Tensor:
    """The unit-norm whole-target kernel of a (1, C, h, w) template map centred on its target (its centre
    cells, :func:`~bdtrack.tracking.correlation.centre_kernel`). With ``scale`` ≠ 1 the map is first
    resized by that factor (bilinear): the kernel of the target seen ``scale`` times larger."""
    if scale != 1.0:
        template = F.interpolate(template, scale_factor=scale, mode="bilinear", align_corners=False)
        w_cells, h_cells = w_cells * scale, h_cells * scale
    return centre_kernel(template, w_cells, h_cells)[0]


def kernel_map(
    search: torch.Tensor, template: torch.Tensor, w_cells: float, h_cells: float, scale: float = 1.0
) -> torch.Tensor:
    """(1, 1, H, W): the whole-target kernel's (:func:`scaled_kernel`) cosine response, one value per search
    cell, at the cell where the kernel's centre would put the target's centre."""
    kernel = scaled_kernel(template, w_cells, h_cells, scale)
    return cell_centred(cosine_response(search, kernel), kernel)


class MatchingHead(nn.Module):
    """Similarity maps → (score logits, offset, log size change) per search cell.

    Args:
        parts: Side of the part grid (``parts²`` part maps).
        width: Channels of the hidden convolutions.
        scales: Scales of the whole-target kernel, one map each (:func:`kernel_map`).
    """

    def __init__(self, parts: int = 4, width: int = 48, scales: tuple[float, ...] = (1.0,)) -> None:
        super().__init__()
        self.parts = parts
        self.scales = tuple(float(v) for v in scales)
        channels = parts * parts + len(self.scales) + 2
        layers: list[nn.Module] = []
        for i, dilation in enumerate((1, 2, 4, 8)):
            layers += [
                nn.Conv2d(channels if i == 0 else width, width, 3, padding=dilation, dilation=dilation),
                nn.GroupNorm(8, width),
                nn.ReLU(inplace=True),
            ]
        self.body = nn.Sequential(*layers)
        self.score = nn.Conv2d(width, 1, 1)
        self.offset = nn.Conv2d(width, 2, 1)
        self.size = nn.Conv2d(width, 2, 1)
        # The prior of one peak cell among about 1,000 (CenterNet starts at −2.19 for 80 classes).
        nn.init.constant_(self.score.bias, -4.6)
        nn.init.zeros_(self.size.weight)
        nn.init.zeros_(self.size.bias)

    def template_kernels(
        self, template: torch.Tensor, template_boxes: torch.Tensor
    ) -> tuple[torch.Tensor, list[list[torch.Tensor]]]:
        """What the template gives every search: the (B, parts², C) part descriptors and, per sample, the
        whole-target kernel at each of :attr:`scales`.

        Args:
            template: (B, C, h, w) template features, the crop centred on its box.
            template_boxes: (B, 4) normalised template boxes (their size gives the kernel's).
        """
        th, tw = template.shape[-2:]
        kernels = [
            [scaled_kernel(template[i : i + 1], float(box[2]) * tw, float(box[3]) * th, scale) for scale in self.scales]
            for i, box in enumerate(template_boxes)
        ]
        return part_descriptors(template, template_boxes, self.parts), kernels

    def inputs(
        self,
        search: torch.Tensor,
        template_kernels: tuple[torch.Tensor, list[list[torch.Tensor]]],
        ref_cells: torch.Tensor,
    ) -> torch.Tensor:
        """(B, parts² + len(scales) + 2, H, W) the head's input maps.

        Args:
            search: (B, C, H, W) search features.
            template_kernels: :meth:`template_kernels` of the templates.
            ref_cells: (B, 2) width and height of the previous box in search cells.
        """
        _, _, h, w = search.shape
        descriptors, kernels = template_kernels
        parts = part_maps(search, descriptors)
        whole = [
            torch.cat([cell_centred(cosine_response(search[i : i + 1], k), k) for k in sample], dim=1)
            for i, sample in enumerate(kernels)
        ]
        ref = torch.log(ref_cells / REF_CELLS)[:, :, None, None].expand(-1, -1, h, w)
        return torch.cat([parts, torch.cat(whole), ref.to(search.dtype)], dim=1)

    def forward(self, maps: torch.Tensor) -> dict[str, torch.Tensor]:
        x = self.body(maps)
        return {"score": self.score(x)[:, 0], "offset": torch.sigmoid(self.offset(x)), "size": self.size(x)}
