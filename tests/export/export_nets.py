"""Small networks for the export and engine tests, with exit gates tuned so that exits vary by frame."""

from __future__ import annotations

from pathlib import Path

import torch
from tests.conftest import tiny_model_config

from bdtrack.evaluation.speed import MovingTargetClip, spread_exit_gates
from bdtrack.models import build_model
from bdtrack.models.bdtrack import BDTrackNet


def test_clip(frames: int = 20) -> MovingTargetClip:
    """A 320×240 clip with a 40×30 target."""
    return MovingTargetClip(frames, (240, 320), (40, 30), seed=1)


test_clip.__test__ = False  # a helper, not a test


def track_cli_args(folder: Path, frames: int) -> list[str]:
    """``bdtrack track`` arguments for a tiny random network saved in ``folder`` and :func:`test_clip`'s
    first ``frames`` frames written there as PNGs, started on the clip's box."""
    import cv2

    from bdtrack.models.checkpoint import save_model

    weights = save_model(build_model(tiny_model_config()), folder / "tiny.safetensors")
    clip = test_clip(frames)
    images = folder / "frames"
    images.mkdir()
    for i in range(len(clip)):
        cv2.imwrite(str(images / f"{i:04d}.png"), clip.frame(i))
    x, y, w, h = clip.box(0)
    return ["track", str(images), "--init", f"{x},{y},{w},{h}", "--weights", str(weights), "--no-progress"]


def varied_exit_net(seed: int = 0, **changes: object) -> BDTrackNet:
    """A random 128/256 px network (6 blocks, d 32, n_enf 2; config ``changes`` on top) whose gates exit at
    different depths (:func:`bdtrack.evaluation.speed.spread_exit_gates` on :func:`test_clip`). The score
    head's bias is raised so the top score stays above OpenCV TrackerVit's 0.2 threshold."""
    torch.manual_seed(seed)
    net = build_model(tiny_model_config(template_size=128, search_size=256, **changes)).eval()
    spread_exit_gates(net, test_clip())
    with torch.no_grad():
        net.box_head.conv5_ctr.bias.fill_(2.0)
    return net


def assert_same_output(got, want, atol: float) -> None:
    """Two engines' outputs for one crop: the same exit depth, and maps within ``atol``."""
    import numpy as np

    assert got.exit_layer == want.exit_layer
    for key in ("score_map", "size_map", "offset_map"):
        np.testing.assert_allclose(getattr(got, key), getattr(want, key), atol=atol, err_msg=key)


def eliminating_net() -> BDTrackNet:
    """:func:`varied_exit_net` with candidate elimination in block 2 (inside the stem) and block 4 (a gated
    block of its own), keep ratio 0.6: 256 → 154 → 93 search tokens."""
    return varied_exit_net(ce_blocks=(2, 4), ce_keep_ratio=0.6)


def shared_export(net: BDTrackNet, tmp_path_factory, runtime_format: str = "onnx"):
    """One export per network and format for the whole test session (the test files share it)."""
    from bdtrack.export.manifest import weights_sha256
    from bdtrack.tracking.engines_export import ensure_export

    base = tmp_path_factory.getbasetemp() / f"export-{weights_sha256(net)[:12]}"
    onnx_manifest = ensure_export(net, base.with_name(base.name + "-onnx"))
    if runtime_format == "onnx":
        return onnx_manifest
    ir = base.with_name(base.name + "-openvino")
    if (ir / "manifest.json").is_file():
        return ensure_export(net, ir, "openvino")
    from bdtrack.export.openvino import onnx_to_openvino

    return onnx_to_openvino(onnx_manifest, ir)
