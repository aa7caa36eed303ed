"""The EfficientNet-Lite0 stem (``model.stem=efficientnet_lite0``) exports: PyTorch, ONNX Runtime and OpenVINO
give the same maps and exits in fp32, and ``backend="auto"`` picks OpenVINO for it."""

import numpy as np
import pytest
import torch
from tests.conftest import tiny_model_config
from tests.export.export_nets import test_clip

from bdtrack.config import TrackConfig
from bdtrack.evaluation.speed import box_iou
from bdtrack.models import build_model
from bdtrack.tracking import Tracker
from bdtrack.tracking.engine import TorchEngine
from bdtrack.tracking.engines_export import build_export_engine, ensure_export


@pytest.fixture(scope="module")
def lite_net():
    """4 blocks of width 32 on the ImageNet Lite0 stages up to stride 16, 64/128 px crops."""
    torch.manual_seed(0)
    cfg = tiny_model_config(stem="efficientnet_lite0", template_size=64, search_size=128, depth=4)
    return build_model(cfg).eval()


@pytest.fixture(scope="module")
def lite_export(lite_net, tmp_path_factory):
    return ensure_export(lite_net, tmp_path_factory.mktemp("lite0-export"))


def _crops(n):
    rng = np.random.default_rng(0)
    template = rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)
    return template, [rng.integers(0, 256, (128, 128, 3), dtype=np.uint8) for _ in range(n)]


@pytest.mark.parametrize("policy", ["full", "dynamic"])
def test_lite0_stem_maps_agree_in_pytorch_onnxruntime_and_openvino(lite_net, lite_export, policy):
    assert lite_export.model["stem"] == "efficientnet_lite0"
    template, searches = _crops(3)
    engines = [TorchEngine(lite_net, exit_policy=policy)] + [
        build_export_engine(None, backend, "fp32", policy, lite_export.root, threads=1)
        for backend in ("onnxruntime", "openvino")
    ]
    for engine in engines:
        engine.set_template(template)
    for x in searches:
        ref, *others = (engine.run(x) for engine in engines)
        for got in others:
            assert got.exit_layer == ref.exit_layer
            np.testing.assert_allclose(got.score_map, ref.score_map, atol=1e-4)
            np.testing.assert_allclose(got.size_map, ref.size_map, atol=1e-4)
            np.testing.assert_allclose(got.offset_map, ref.offset_map, atol=1e-4)


def test_auto_tracks_a_lite0_network_in_openvino(lite_net, lite_export):
    clip = test_clip(4)
    trackers = [
        Tracker.from_net(lite_net, TrackConfig(), export_dir=lite_export.root),
        Tracker.from_net(lite_net, TrackConfig(), backend="torch"),
    ]
    assert trackers[0].backend.backend == "openvino"
    boxes = []
    for tracker in trackers:
        tracker.initialize(clip.frame(0), clip.box(0))
        boxes.append([tracker.track(clip.frame(i)).box for i in range(1, len(clip))])
    assert min(box_iou(a, b) for a, b in zip(*boxes, strict=True)) >= 0.99
