"""int8 graphs for ONNX Runtime and OpenVINO: static quantisation of the export, calibrated on tracker crops;
parity with fp32."""

import numpy as np
import onnx
import pytest
from tests.export.export_nets import shared_export, test_clip

from bdtrack.config import TrackConfig
from bdtrack.evaluation.speed import MovingTargetClip, box_iou
from bdtrack.export.manifest import ExportError
from bdtrack.export.quantize import quantize_export, quantize_openvino
from bdtrack.tracking import Tracker
from bdtrack.tracking.engines_export import build_export_engine
from bdtrack.tracking.int8_calibration import calibration_crops


def _clip_sequences(n=2, frames=6):
    """Moving-target clips other than the test clip (other textures), with their boxes."""
    for seed in range(n):
        clip = MovingTargetClip(frames, (240, 320), (40, 30), seed=seed + 5)
        yield f"clip{seed}", [clip.frame(i) for i in range(frames)], np.array([clip.box(i) for i in range(frames)])


@pytest.fixture(scope="module")
def crops():
    return calibration_crops(_clip_sequences(), 128, 256, frames_per_sequence=4, source="two moving-target clips")


@pytest.fixture(scope="module")
def fp32_export(net, tmp_path_factory):
    return shared_export(net, tmp_path_factory)


@pytest.fixture(scope="module")
def int8_export(fp32_export, crops):
    return quantize_export(fp32_export, crops)


def test_calibration_crops_are_the_trackers_crops(crops):
    assert len(crops.templates) == 2 and [len(xs) for xs in crops.searches] == [4, 4]
    assert crops.templates[0].shape == (128, 128, 3) and crops.searches[0][0].shape == (256, 256, 3)
    assert crops.templates[0].dtype == np.uint8 and crops.templates[0].std() > 10
    with pytest.raises(ValueError, match="has no sequence with two visible boxes"):
        calibration_crops([("empty", [np.zeros((8, 8, 3), np.uint8)], np.full((1, 4), np.nan))], 128, 256)


def test_int8_graphs_are_quantised_with_float_gates(int8_export, fp32_export):
    q = int8_export.quantization
    assert q["ops"] == ["MatMul", "Gemm", "Conv"] and q["exit_gates"] == "float" and q["calibration_crops"] == 8
    assert int8_export.root.parent == fp32_export.root and int8_export.root.name == f"int8-{q['key']}"
    assert set(int8_export.graphs) == set(fp32_export.graphs) - {"full", "trackervit"}
    model = onnx.load(str(int8_export.path("depth_4")))
    ops = [n.op_type for n in model.graph.node]
    assert ops.count("QuantizeLinear") > 10 and ops.count("DequantizeLinear") > 10
    int8_weights = [t for t in model.graph.initializer if t.data_type == onnx.TensorProto.INT8]
    assert len(int8_weights) >= 4 * 4  # qkv, proj, fc1, fc2 of each of the 4 blocks at least
    produced = {o: n for n in model.graph.node for o in n.output}
    gates = [n for n in model.graph.node if "exit_gates" in n.name and n.op_type == "Gemm"]
    assert len(gates) == 3  # gates 2, 3 and 4
    for gate in gates:
        assert all(produced[i].op_type != "DequantizeLinear" for i in gate.input if i in produced), gate.name


def fp32_and_int8_paths(backend, fp32_folder, int8_folder, policy="dynamic"):
    """Each engine's own path over the test clip: the per-frame results of fp32, then of int8."""
    clip = test_clip(20)
    runs = []
    for precision, folder in (("fp32", fp32_folder), ("int8", int8_folder)):
        engine = build_export_engine(None, backend, precision, policy, export_dir=folder, threads=1)
        assert getattr(engine.runtime, "effective_precision", precision) == precision
        tracker = Tracker(engine, TrackConfig(exit_policy=policy), 128, 256)
        tracker.initialize(clip.frame(0), clip.box(0))
        runs.append([tracker.track(clip.frame(i)) for i in range(1, len(clip))])
    ious = [box_iou(a.box, b.box) for a, b in zip(*runs, strict=True)]
    same_exit = float(np.mean([a.exit_layer == b.exit_layer for a, b in zip(*runs, strict=True)]))
    return runs, ious, same_exit


def test_int8_tracks_like_fp32(net, fp32_export, int8_export):
    runs, ious, same_exit = fp32_and_int8_paths("onnxruntime", fp32_export.root, int8_export.root)
    assert np.mean(ious) >= 0.95, ious
    assert same_exit >= 0.6, (same_exit, [r.exit_layer for r in runs[0]], [r.exit_layer for r in runs[1]])


def test_int8_folder_is_reused_and_checked(fp32_export, int8_export, crops):
    stamp = (int8_export.root / "manifest.json").stat().st_mtime_ns
    assert quantize_export(fp32_export, crops) == int8_export
    assert (int8_export.root / "manifest.json").stat().st_mtime_ns == stamp
    with pytest.raises(ExportError, match="holds int8 graphs; precision 'fp32' was asked for"):
        build_export_engine(None, "onnxruntime", "fp32", export_dir=int8_export.root)
    with pytest.raises(ExportError, match="is not an fp32 ONNX export"):
        quantize_export(int8_export, crops)


def test_int8_is_refused_where_it_does_not_run(net, fp32_export):
    with pytest.raises(ValueError, match="precision 'int8' is not one of fp32, bf16, fp16"):
        Tracker.from_net(net, precision="int8", backend="torch")


# ---------------------------------------------------------------------- OpenVINO (NNCF)
@pytest.fixture(scope="module")
def ov_int8_full(net, fp32_export, crops):
    """The int8 IR of the graphs the ``full`` policy runs."""
    return quantize_openvino(fp32_export, crops, ["template", f"depth_{net.cfg.depth}"])


def _fake_quantized(manifest, graph):
    import openvino as ov

    model = ov.Core().read_model(str(manifest.path(graph)))
    fq = [op for op in model.get_ops() if op.get_type_name() == "FakeQuantize"]
    consumers = {t.get_node().get_friendly_name() for op in fq for t in op.output(0).get_target_inputs()}
    return fq, consumers


def test_openvino_int8_quantises_the_blocks_and_keeps_stem_head_and_gates_float(net, ov_int8_full, fp32_export):
    q = ov_int8_full.quantization
    assert ov_int8_full.runtime_format == "openvino" and q["exit_gates"] == "float" and q["calibration_crops"] == 8
    assert ov_int8_full.root.parent == fp32_export.root and ov_int8_full.root.name == f"int8-openvino-{q['key']}"
    assert set(ov_int8_full.graphs) == {"template", f"depth_{net.cfg.depth}"}
    assert not _fake_quantized(ov_int8_full, "template")[0]  # the template graph is the patch embedding: float
    fq, consumers = _fake_quantized(ov_int8_full, f"depth_{net.cfg.depth}")
    assert len(fq) > 4 * net.cfg.depth  # inputs and weights of qkv, proj, fc1, fc2 of every block at least
    assert any("blocks" in name for name in consumers)
    assert not [name for name in consumers if any(part in name for part in ("patch_embed", "box_head", "exit_gates"))]


def test_openvino_int8_tracks_like_fp32(net, fp32_export, ov_int8_full):
    _, ious, _ = fp32_and_int8_paths("openvino", fp32_export.root, ov_int8_full.root, "full")
    assert np.mean(ious) >= 0.95, ious


def test_openvino_int8_folder_grows_by_the_graphs_a_policy_adds(fp32_export, crops, tmp_path):
    first = quantize_openvino(fp32_export, crops, ["template"], out_dir=tmp_path / "int8")
    stamp = (first.root / "template.xml").stat().st_mtime_ns
    assert quantize_openvino(fp32_export, crops, ["template"], out_dir=first.root) == first  # nothing to do
    grown = quantize_openvino(fp32_export, crops, ["template", "head"], out_dir=first.root)
    assert grown.root == first.root and set(grown.graphs) == {"template", "head"}
    assert (grown.root / "template.xml").stat().st_mtime_ns == stamp  # kept, not made again
    with pytest.raises(ExportError, match="holds int8 graphs; precision 'fp32' was asked for"):
        build_export_engine(None, "openvino", "fp32", "full", export_dir=grown.root)
    with pytest.raises(ExportError, match="holds fp32 graphs; precision 'int8' was asked for"):
        from bdtrack.tracking.engines_openvino import OpenVinoGraphs

        OpenVinoGraphs(fp32_export, "int8")
    with pytest.raises(ExportError, match="is not an fp32 ONNX export"):
        quantize_openvino(grown, crops)


def test_openvino_int8_keeps_the_early_exit(net, fp32_export, ov_int8_full, crops):
    # Every graph the engine can run, added to the full policy's folder (its depth graph is not made again).
    depth = ov_int8_full.root / f"depth_{net.cfg.depth}.xml"
    stamp = depth.stat().st_mtime_ns
    int8 = quantize_openvino(fp32_export, crops)
    assert int8.root == ov_int8_full.root and depth.stat().st_mtime_ns == stamp
    assert {"stem", "head", f"block_{net.cfg.depth - 1}"} <= set(int8.graphs)
    runs, ious, same_exit = fp32_and_int8_paths("openvino", fp32_export.root, int8.root)
    assert len({r.exit_layer for r in runs[0]}) > 1  # the gates really vary the depth here
    assert np.mean(ious) >= 0.95, ious
    assert same_exit >= 0.6, (same_exit, [r.exit_layer for r in runs[0]], [r.exit_layer for r in runs[1]])


@pytest.mark.slow
def test_auto_int8_quantises_on_the_synthetic_train_split(net, tmp_path):
    full = TrackConfig(exit_policy="full")  # two graphs to quantise (template, the full depth)
    tracker = Tracker.from_net(net, full, precision="int8", export_dir=tmp_path, threads=1)
    manifest = tracker.engine.manifest
    assert set(manifest.graphs) == {"template", f"depth_{net.cfg.depth}"}
    assert tracker.backend.backend == "openvino"
    why = "OpenVINO and NNCF are installed: OpenVINO runs int8"
    assert tracker.backend.reason == f"{why}; exported the network to {manifest.root}"
    assert manifest.root.parent == tmp_path
    assert manifest.quantization["calibration"] == "synth train seed 0, 8 sequences x 8 frames"
    assert manifest.quantization["calibration_crops"] == 64
    again = Tracker.from_net(net, full, precision="int8", export_dir=tmp_path, threads=1)
    assert again.backend.reason == f"{why}; export reused from {manifest.root}"
