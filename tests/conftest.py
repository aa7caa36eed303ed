"""Shared fixtures: small model configs that run in milliseconds, and seeded torch."""

from __future__ import annotations

import os

import pytest
import torch

from bdtrack.config import ModelConfig

os.environ.setdefault("HF_HUB_OFFLINE", "1")
torch.set_num_threads(min(2, torch.get_num_threads()))


def tiny_model_config(**overrides: object) -> ModelConfig:
    """A BDTrack network with the real structure at toy width: 6 blocks, d 32, 32/64 px crops."""
    base = dict(
        name="tiny", embed_dim=32, depth=6, num_heads=2, template_size=32, search_size=64, n_enf=2, head_channels=32
    )
    base.update(overrides)
    return ModelConfig(**base)


@pytest.fixture(scope="session", autouse=True)
def _export_cache(tmp_path_factory):
    """Exports of backend auto (the default) go to a folder of this test session, not the user's cache;
    set in the environment so that CLI subprocesses use it too."""
    previous = os.environ.get("BDTRACK_CACHE_DIR")
    os.environ["BDTRACK_CACHE_DIR"] = str(tmp_path_factory.mktemp("bdtrack-cache"))
    yield
    if previous is None:
        os.environ.pop("BDTRACK_CACHE_DIR", None)
    else:
        os.environ["BDTRACK_CACHE_DIR"] = previous


@pytest.fixture
def tiny_cfg() -> ModelConfig:
    return tiny_model_config()


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)
