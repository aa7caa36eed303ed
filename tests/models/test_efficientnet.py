"""EfficientNet-Lite0 stages against the ImageNet weights of the wheel: the file must classify real photos
as ImageNet does, which only holds when our layout, padding and normalisation match those the weights
were trained with."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from bdtrack.config import ConfigError, ModelConfig
from bdtrack.models import efficientnet as eff
from bdtrack.models.bdtrack import BDTrackNet

skimage_data = pytest.importorskip("skimage.data")
cv2 = pytest.importorskip("cv2")


class _Classifier(nn.Module):
    """All 16 blocks, the 1×1 head to 1280 and the classifier of the wheel (test-only)."""

    def __init__(self) -> None:
        super().__init__()
        self._conv_stem = eff.SameConv2d(3, 32, 3, stride=2, bias=False)
        self._bn0 = nn.BatchNorm2d(32, eps=eff.BN_EPS)
        self._blocks = nn.ModuleList(eff.MBConv(*a) for a in eff.lite0_block_args())
        self._conv_head = nn.Conv2d(320, 1280, 1, bias=False)
        self._bn1 = nn.BatchNorm2d(1280, eps=eff.BN_EPS)
        self._fc = nn.Linear(1280, 1000)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.relu6(self._bn0(self._conv_stem(x)))
        for b in self._blocks:
            x = b(x)
        return self._fc(F.relu6(self._bn1(self._conv_head(x))).mean((2, 3)))


def _lite_input(rgb: np.ndarray) -> torch.Tensor:
    x = cv2.resize(rgb, (224, 224), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
    return torch.from_numpy((x - 0.5) / 0.5).permute(2, 0, 1)[None]


def test_wheel_weights_classify_real_photos():
    net = _Classifier().eval()
    net.load_state_dict(torch.load(eff.lite0_weights_path(), weights_only=True))
    with torch.no_grad():
        cat = net(_lite_input(skimage_data.chelsea())).softmax(-1)[0]
        coffee = net(_lite_input(skimage_data.coffee())).softmax(-1)[0]
    # ImageNet classes 281-285 are the domestic cats (285 Egyptian cat); 967 is espresso.
    assert int(cat.argmax()) in range(281, 286)
    assert float(cat[281:286].sum()) > 0.8
    assert int(coffee.argmax()) == 967


def test_same_padding_matches_tensorflow_rule():
    conv = eff.SameConv2d(1, 1, 5, stride=2, bias=False)
    nn.init.ones_(conv.weight)
    x = torch.ones(1, 1, 8, 8)
    with torch.no_grad():
        y = conv(x)
    assert y.shape[-2:] == (4, 4)  # ceil(8 / 2)
    # SAME pads 3 in total: 1 before, 2 after. Output (0, 0) sees rows/cols -1..3: a 4×4 block of ones.
    assert float(y[0, 0, 0, 0]) == 16.0
    # Output (3, 3) sees rows/cols 5..9, of which 5..7 exist: 3×3.
    assert float(y[0, 0, 3, 3]) == 9.0


def test_features_stride_and_channels():
    f8, f16 = eff.EfficientNetLiteFeatures(8), eff.EfficientNetLiteFeatures(16)
    x = torch.zeros(1, 3, 128, 128)
    assert f8(x).shape == (1, 40, 16, 16)
    assert f16(x).shape == (1, 112, 8, 8)
    with pytest.raises(ValueError, match="stride"):
        eff.EfficientNetLiteFeatures(4)


def test_frozen_stem_in_the_tracker_network():
    cfg = ModelConfig(stem="efficientnet_lite0", patch_size=16, template_size=64, search_size=128)
    net = BDTrackNet(cfg).train()
    stem = net.backbone.patch_embed
    assert not any(p.requires_grad for p in stem.cnn.parameters())
    assert all(not m.training for m in stem.cnn.modules())  # BatchNorm keeps the ImageNet statistics
    assert stem.proj.weight.requires_grad
    reference = torch.load(eff.lite0_weights_path(), weights_only=True)
    assert torch.equal(stem.cnn._blocks[3]._depthwise_conv.weight, reference["_blocks.3._depthwise_conv.weight"])
    out = net(torch.zeros(2, 3, 64, 64), torch.zeros(2, 3, 128, 128), policy="full")
    assert out["score_map"].shape == (2, 1, 8, 8)
    assert out["tokens"].shape == (2, 16 + 64, 192)


def test_stem_config_is_checked():
    with pytest.raises(ConfigError, match="stride 8 or 16"):
        ModelConfig(stem="efficientnet_lite0", patch_size=32, template_size=64, search_size=128)
    with pytest.raises(ConfigError, match=r"model\.stem"):
        ModelConfig(stem="resnet")
