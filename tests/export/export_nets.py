"""Small networks for the export and engine tests, with exit gates tuned so that exits vary by frame."""

from __future__ import annotations

import numpy as np
import torch
from tests.conftest import tiny_model_config

from bdtrack.config import TrackConfig
from bdtrack.export.bench import MovingTargetClip
from bdtrack.models import build_model
from bdtrack.models.bdtrack import BDTrackNet
from bdtrack.tracking import Tracker


def test_clip(frames: int = 20) -> MovingTargetClip:
    """A 320×240 clip with a 40×30 target."""
    return MovingTargetClip(frames, (240, 320), (40, 30), seed=1)


test_clip.__test__ = False  # a helper, not a test


def varied_exit_net(seed: int = 0, spread: float = 2.0, centre: float = -1.0) -> BDTrackNet:
    """A random 128/256 px network (6 blocks, d 32, n_enf 2) whose gates exit at different depths.

    Each gate's logit is rescaled to mean ``centre`` and standard deviation ``spread`` over the frames
    of :func:`test_clip` (measured at full depth), so the cumulative exit score crosses 1 − ε after a
    varying number of gates. The score head's bias is raised so the top score stays above OpenCV
    TrackerVit's 0.2 threshold.
    """
    torch.manual_seed(seed)
    net = build_model(tiny_model_config(template_size=128, search_size=256)).eval()
    logits: dict[str, list[float]] = {b: [] for b in net.exit_gates}
    hooks = [
        g.fc.register_forward_hook(lambda m, i, o, b=b: logits[b].append(float(o.reshape(-1)[0])))
        for b, g in net.exit_gates.items()
    ]
    clip = test_clip()
    tracker = Tracker.from_net(net, TrackConfig(exit_policy="full"))
    tracker.initialize(clip.frame(0), clip.box(0))
    for i in range(1, len(clip)):
        tracker.track(clip.frame(i))
    for h in hooks:
        h.remove()
    with torch.no_grad():
        for b, gate in net.exit_gates.items():
            m, s = float(np.mean(logits[b])), float(np.std(logits[b])) + 1e-6
            scale = spread / s
            gate.fc.weight.mul_(scale)
            gate.fc.bias.copy_(gate.fc.bias * scale - m * scale + centre)
        net.box_head.conv5_ctr.bias.fill_(2.0)
    return net.eval()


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
