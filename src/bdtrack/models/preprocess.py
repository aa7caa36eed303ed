"""What the network expects of its input: ImageNet mean/std normalisation of RGB crops.

One home for the constants and the two normalisers, imported by tracking (uint8 crops), training (float
crops) and export (which folds the normalisation into the patch embedding).
"""

from __future__ import annotations

import torch
from torch import nn

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class Normalize(nn.Module):
    """uint8 (B, H, W, 3) RGB → float (B, 3, H, W), /255, ImageNet mean/std (buffers follow the device)."""

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1) * 255.0, persistent=False)
        self.register_buffer("inv_std", 1.0 / (torch.tensor(IMAGENET_STD).view(1, 3, 1, 1) * 255.0), persistent=False)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = images.permute(0, 3, 1, 2).float()
        return (x - self.mean) * self.inv_std


class ImageNormalize(nn.Module):
    """float RGB (B, 3, H, W) in [0, 1] → (x − mean)/std with the ImageNet constants.

    The float-CHW counterpart of :class:`Normalize` (uint8 HWC): for x = u8/255 both give the same
    values, so training and tracking see identically normalised crops.
    """

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("inv_std", 1.0 / torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return (images - self.mean) * self.inv_std
