"""The BDTrack network: backbone (``vit``), exit gates (``exits``), head (``head``), assembly (``bdtrack``)."""

from __future__ import annotations

import dataclasses

from bdtrack.config import ConfigError, ModelConfig
from bdtrack.models.bdtrack import BDTrackNet

MODEL_PRESETS: dict[str, ModelConfig] = {
    "bdtrack_deit_tiny": ModelConfig(),
    "bdtrack_vit_tiny": ModelConfig(name="bdtrack_vit_tiny", backbone="vit_tiny"),
    "baseline_deit_tiny": ModelConfig(name="baseline_deit_tiny", deem=False),
    "bdtrack_deit_tiny_ce": ModelConfig(name="bdtrack_deit_tiny_ce", ce_blocks=(4, 7, 10), ce_keep_ratio=0.7),
}


def model_config(name: str, **overrides: object) -> ModelConfig:
    """The preset ``name`` with field overrides."""
    if name not in MODEL_PRESETS:
        raise ConfigError(f"unknown model {name!r}; presets: {', '.join(MODEL_PRESETS)}")
    return dataclasses.replace(MODEL_PRESETS[name], **overrides)


def build_model(cfg: ModelConfig | str) -> BDTrackNet:
    """A network with fresh weights from a config or a preset name."""
    if isinstance(cfg, str):
        cfg = model_config(cfg)
    return BDTrackNet(cfg)


__all__ = ["MODEL_PRESETS", "BDTrackNet", "ModelConfig", "build_model", "model_config"]
