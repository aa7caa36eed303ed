"""Candidate elimination in the exported graphs: the same boxes, exits and running tokens as PyTorch."""

import numpy as np
import onnx
import pytest
from tests.export.export_nets import assert_same_output, eliminating_net, shared_export, test_clip, varied_exit_net

from bdtrack.config import TrackConfig
from bdtrack.evaluation.speed import box_iou
from bdtrack.export.quantize import quantize_export, quantize_openvino
from bdtrack.tracking import Tracker
from bdtrack.tracking.engine import TorchEngine
from bdtrack.tracking.engines_cuda import cuda_graph_engine
from bdtrack.tracking.engines_export import build_export_engine
from bdtrack.tracking.int8_calibration import calibration_crops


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
            assert_same_output(got, want, atol=1e-4)
    assert spec.stats["hits"] > 0 and spec.stats["early"] > 0 and spec.stats["late"] > 0


@pytest.fixture(scope="module")
def late_net():
    """Elimination only after the stem (block 4): the stem and the first gated depths hand on every index."""
    return varied_exit_net(ce_blocks=(4,), ce_keep_ratio=0.6)


@pytest.mark.parametrize("backend", ["onnxruntime", "openvino", "pieces"])
def test_elimination_after_the_stem_tracks_like_pytorch(late_net, tmp_path_factory, backend):
    clip = test_clip(12)
    ref_boxes, ref_layers = _run(Tracker.from_net(late_net, TrackConfig(), backend="torch"), clip)
    if backend == "pieces":  # the CUDA-graph engine's code, run eagerly on the CPU
        engine = cuda_graph_engine(late_net, "cpu", "fp32")
        tracker = Tracker(engine, TrackConfig(), 128, 256)
    else:
        folder = shared_export(late_net, tmp_path_factory, "openvino" if backend == "openvino" else "onnx").root
        tracker = Tracker.from_net(late_net, TrackConfig(), backend=backend, export_dir=folder)
    boxes, layers = _run(tracker, clip)
    assert len(set(ref_layers)) >= 2 and layers == ref_layers
    assert min(box_iou(a, b) for a, b in zip(boxes, ref_boxes, strict=True)) >= 0.99
    manifest = shared_export(late_net, tmp_path_factory)
    assert manifest.graphs["stem"].outputs["keep"].shape == (1, 256)  # nothing dropped yet
    assert manifest.graphs["block_3"].outputs["keep_out"].shape == (1, 154)


@pytest.mark.parametrize("backend", ["onnxruntime", "openvino"])
def test_int8_keeps_the_elimination_scores_float_and_tracks_like_fp32(net, tmp_path_factory, backend):
    fp32 = shared_export(net, tmp_path_factory)
    crops = calibration_crops(
        [("clip", [test_clip(6).frame(i) for i in range(6)], np.array([test_clip(6).box(i) for i in range(6)]))],
        128,
        256,
        frames_per_sequence=4,
        source="one moving-target clip",
    )
    if backend == "onnxruntime":
        int8 = quantize_export(fp32, crops)
        model = onnx.load(str(int8.path("depth_6")), load_external_data=False)
        produced = {o: n for n in model.graph.node for o in n.output}
        scores = [n for n in model.graph.node if "ce_scores" in n.name and n.op_type == "MatMul"]
        assert len(scores) == 2  # one per elimination block
        for node in scores:
            assert all(produced[i].op_type != "DequantizeLinear" for i in node.input if i in produced), node.name
    else:  # the full policy's graph, and the host loop's: the stem and block graphs take keep as an input
        blocks = [f"block_{b}" for b in range(net.cfg.n_enf, net.cfg.depth)]
        int8 = quantize_openvino(fp32, crops, ["template", "depth_6", "stem", *blocks, "head"])
    clip = test_clip(12)
    for policy in ("full", "dynamic"):
        runs = []
        for precision, folder in (("fp32", fp32.root), ("int8", int8.root)):
            engine = build_export_engine(
                None, backend, precision, policy, export_dir=folder, threads=1, speculate=False
            )
            runs.append(_run(Tracker(engine, TrackConfig(exit_policy=policy), 128, 256), clip)[0])
        assert np.mean([box_iou(a, b) for a, b in zip(*runs, strict=True)]) >= 0.9, policy


def test_trackervit_file_of_an_eliminating_model_runs_in_opencv_dnn(net, tmp_path_factory):
    import cv2

    from bdtrack.models.preprocess import IMAGENET_MEAN, IMAGENET_STD

    rng = np.random.default_rng(4)
    z = rng.integers(0, 256, (128, 128, 3), dtype=np.uint8)
    x = rng.integers(0, 256, (256, 256, 3), dtype=np.uint8)
    ref = TorchEngine(net, exit_policy="full")
    ref.set_template(z)
    want = ref.run(x)
    dnn = cv2.dnn.readNet(str(shared_export(net, tmp_path_factory).path("trackervit")))
    params = cv2.dnn.Image2BlobParams()
    params.mean = tuple(np.array(IMAGENET_MEAN) * 255.0)
    params.scalefactor = tuple(1.0 / np.array(IMAGENET_STD) / 255.0)
    for name, crop in (("template", z), ("search", x)):  # the RGB crops seen as BGR images, as TrackerVit does
        dnn.setInput(cv2.dnn.blobFromImageWithParams(np.ascontiguousarray(crop[..., ::-1]), params), name)
    score, size, _ = dnn.forward(["output1", "output2", "output3"])
    np.testing.assert_allclose(score[0, 0], want.score_map, atol=1e-4)
    np.testing.assert_allclose(size[0], want.size_map, atol=1e-4)
