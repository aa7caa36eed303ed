"""Candidate elimination in the exported graphs: the same boxes, exits and running tokens as PyTorch."""

import numpy as np
import pytest
from tests.export.export_nets import eliminating_net, shared_export, test_clip

from bdtrack.config import TrackConfig
from bdtrack.evaluation.speed import box_iou
from bdtrack.tracking import Tracker
from bdtrack.tracking.engine import TorchEngine
from bdtrack.tracking.engines_export import build_export_engine


@pytest.fixture(scope="module")
def net():
    return eliminating_net()


def _run(tracker, clip):
    tracker.initialize(clip.frame(0), clip.box(0))
    results = [tracker.track(clip.frame(i)) for i in range(1, len(clip))]
    return [r.box for r in results], [r.exit_layer for r in results]


def test_graphs_pass_the_running_tokens(net, tmp_path_factory):
    manifest = shared_export(net, tmp_path_factory)
    stem, block = manifest.graphs["stem"], manifest.graphs["block_3"]
    assert stem.outputs["keep"].shape == (1, 154) and stem.outputs["keep"].dtype == "int64"
    assert block.inputs["keep"].shape == (1, 154) and block.outputs["keep_out"].shape == (1, 93)
    assert manifest.graphs["head"].inputs["tokens"].shape == (1, 64 + 256, 32)  # every position
    assert manifest.graphs["depth_6"].outputs["keep_5"].shape == (1, 93)


@pytest.mark.parametrize("backend", ["onnxruntime", "openvino"])
def test_exported_elimination_tracks_like_pytorch(net, tmp_path_factory, backend):
    export_dir = shared_export(net, tmp_path_factory, "openvino" if backend == "openvino" else "onnx").root
    clip = test_clip()
    ref_boxes, ref_layers = _run(Tracker.from_net(net, TrackConfig(), backend="torch"), clip)
    boxes, layers = _run(Tracker.from_net(net, TrackConfig(), backend=backend, export_dir=export_dir), clip)
    assert len(set(ref_layers)) >= 2, f"the gates should make exits vary; got {ref_layers}"
    assert layers == ref_layers
    assert min(box_iou(a, b) for a, b in zip(boxes, ref_boxes, strict=True)) >= 0.99


def test_every_exit_path_gives_pytorchs_maps(net, tmp_path_factory):
    """The host loop and every speculation outcome (early, exact and late guesses, forced) hand the
    running tokens on from graph to graph as PyTorch's loop does."""
    export_dir = shared_export(net, tmp_path_factory).root
    rng = np.random.default_rng(1)
    template = rng.integers(0, 256, (128, 128, 3), dtype=np.uint8)
    ref = TorchEngine(net)
    loop = build_export_engine(None, "onnxruntime", export_dir=export_dir, threads=1, speculate=False)
    spec = build_export_engine(None, "onnxruntime", export_dir=export_dir, threads=1)
    for engine in (ref, loop, spec):
        engine.set_template(template)
    for _ in range(6):
        search = rng.integers(0, 256, (256, 256, 3), dtype=np.uint8)
        want = ref.run(search)
        for guess in [None, *range(net.cfg.n_enf, net.cfg.depth + 1)]:
            if guess is None:
                got = loop.run(search)
            else:
                spec._guess = guess
                got = spec.run(search)
            assert got.exit_layer == want.exit_layer
            np.testing.assert_allclose(got.score_map, want.score_map, atol=1e-4)
            np.testing.assert_allclose(got.size_map, want.size_map, atol=1e-4)
            np.testing.assert_allclose(got.offset_map, want.offset_map, atol=1e-4)
    assert spec.stats["hits"] > 0 and spec.stats["early"] > 0 and spec.stats["late"] > 0
