"""Exported engines against PyTorch: same boxes, same exits, every path of the host-side exit logic."""

import sys

import numpy as np
import pytest
from tests.export.export_nets import assert_same_output, shared_export, test_clip, track_cli_args

from bdtrack.config import TrackConfig
from bdtrack.evaluation.speed import box_iou
from bdtrack.export import MissingDependencyError
from bdtrack.export.manifest import ExportError
from bdtrack.export.openvino import cpu_bf16
from bdtrack.tracking import Tracker
from bdtrack.tracking.engine import TorchEngine
from bdtrack.tracking.engines_export import build_export_engine


@pytest.fixture(scope="module")
def export_dir(net, tmp_path_factory):
    return shared_export(net, tmp_path_factory).root


@pytest.fixture(scope="module")
def ir_dir(net, tmp_path_factory):
    return shared_export(net, tmp_path_factory, "openvino").root


def _run(tracker, clip):
    tracker.initialize(clip.frame(0), clip.box(0))
    results = [tracker.track(clip.frame(i)) for i in range(1, len(clip))]
    return [r.box for r in results], [r.exit_layer for r in results]


@pytest.fixture(scope="module")
def torch_run(net):
    return _run(Tracker.from_net(net, TrackConfig(), backend="torch"), test_clip())


@pytest.mark.parametrize("backend", ["onnxruntime", "openvino"])
def test_fp32_backends_track_like_pytorch(net, export_dir, torch_run, backend):
    boxes, layers = _run(Tracker.from_net(net, TrackConfig(), backend=backend, export_dir=export_dir), test_clip())
    ref_boxes, ref_layers = torch_run
    assert len(set(ref_layers)) >= 3, f"the gates should make exits vary; got {ref_layers}"
    assert layers == ref_layers
    ious = [box_iou(a, b) for a, b in zip(boxes, ref_boxes, strict=True)]
    assert min(ious) >= 0.99, ious


@pytest.mark.parametrize("backend", ["onnxruntime", "openvino"])
@pytest.mark.parametrize("policy", ["full", "fixed:3", "fixed:40"])
def test_fixed_policies_match_pytorch(net, export_dir, backend, policy):
    clip = test_clip(6)
    ref = _run(Tracker.from_net(net, TrackConfig(exit_policy=policy), backend="torch"), clip)
    got = _run(Tracker.from_net(net, TrackConfig(exit_policy=policy), backend=backend, export_dir=export_dir), clip)
    assert got[1] == ref[1] == [min(40, 6) if policy != "fixed:3" else 3] * 5
    assert min(box_iou(a, b) for a, b in zip(got[0], ref[0], strict=True)) >= 0.99


def _crops(net, n=8):
    """Search crops along the PyTorch tracker's own path, and its template crop."""
    clip = test_clip(n + 1)
    seen = {}

    class Spy(TorchEngine):
        def set_template(self, template):
            seen["template"] = template.copy()
            super().set_template(template)

        def run(self, search):
            seen.setdefault("search", []).append(search.copy())
            return super().run(search)

    tracker = Tracker(Spy(net), TrackConfig(), 128, 256)
    _run(tracker, clip)
    return seen["template"], seen["search"]


@pytest.mark.parametrize("backend", ["onnxruntime", "openvino"])
def test_every_speculation_outcome_gives_the_host_loop_answer(net, export_dir, backend):
    template, searches = _crops(net)
    loop = build_export_engine(net, backend, export_dir=export_dir, threads=1, speculate=False)
    spec = build_export_engine(net, backend, export_dir=export_dir, threads=1)
    loop.set_template(template)
    spec.set_template(template)
    for x in searches:
        want = loop.run(x)
        for guess in range(net.cfg.n_enf, net.cfg.depth + 1):
            spec._guess = guess  # force each outcome: early, exact and late guesses
            got = spec.run(x)
            assert_same_output(got, want, atol=1e-5)
    assert spec.stats["hits"] > 0 and spec.stats["early"] > 0 and spec.stats["late"] > 0


def test_openvino_runs_its_own_ir_and_bf16(net, ir_dir, caplog):
    assert (ir_dir / "depth_4.xml").is_file() and (ir_dir / "depth_4.bin").is_file()
    template, searches = _crops(net, 5)
    ref = TorchEngine(net)
    ref.set_template(template)
    fp32 = build_export_engine(None, "openvino", "fp32", export_dir=ir_dir)
    bf16 = build_export_engine(None, "openvino", "bf16", "full", export_dir=ir_dir)
    ref_full = TorchEngine(net, exit_policy="full")
    with caplog.at_level("WARNING", logger="bdtrack.tracking.engines_openvino"):
        for engine in (fp32, bf16, ref_full):
            engine.set_template(template)
    for x in searches:
        want, got = ref.run(x), fp32.run(x)
        assert got.exit_layer == want.exit_layer
        np.testing.assert_allclose(got.score_map, want.score_map, atol=1e-4)
        # bf16 keeps about three significant digits.
        want, got = ref_full.run(x), bf16.run(x)
        assert got.exit_layer == 6
        np.testing.assert_allclose(got.score_map, want.score_map, atol=0.05)
        np.testing.assert_allclose(got.size_map, want.size_map, atol=0.05)
    # What the CPU plugin made of bf16: bf16 where it has bf16, f32 elsewhere, with one warning.
    assert bf16.runtime.effective_precision == ("bf16" if cpu_bf16() else "fp32")
    warned = [r.getMessage() for r in caplog.records if "compiled precision bf16 as f32" in r.getMessage()]
    assert len(warned) == (0 if cpu_bf16() else 1)


def test_onnxruntime_refuses_bf16_and_openvino_ir(net, tmp_path, ir_dir):
    with pytest.raises(ValueError, match="no bf16 kernels"):
        Tracker.from_net(net, TrackConfig(), backend="onnxruntime", precision="bf16", export_dir=tmp_path)
    assert not (tmp_path / "manifest.json").exists()  # refused before exporting anything
    with pytest.raises(ExportError, match="needs an ONNX export"):
        build_export_engine(None, "onnxruntime", export_dir=ir_dir)


def test_bad_arguments_name_the_value(net, export_dir):
    with pytest.raises(ValueError, match="backend 'tensorrt' is not one of auto, torch, onnxruntime, openvino"):
        Tracker.from_net(net, TrackConfig(), backend="tensorrt")
    with pytest.raises(ExportError, match="depth 1"):
        Tracker.from_net(net, TrackConfig(exit_policy="fixed:1"), backend="openvino", export_dir=export_dir)
    with pytest.raises(ValueError, match="runs on the CPU"):
        Tracker.from_net(net, TrackConfig(), device="cuda", backend="openvino", export_dir=export_dir)
    engine = build_export_engine(net, "onnxruntime", export_dir=export_dir)
    with pytest.raises(ValueError, match=r"search crop must be a uint8 array of shape \(256, 256, 3\)"):
        engine.run(np.zeros((128, 128, 3), np.uint8))
    with pytest.raises(RuntimeError, match="set_template"):
        engine.run(np.zeros((256, 256, 3), np.uint8))


@pytest.mark.parametrize(("backend", "module"), [("onnxruntime", "onnxruntime"), ("openvino", "openvino")])
def test_missing_runtime_says_how_to_install_it(net, export_dir, monkeypatch, backend, module):
    monkeypatch.setitem(sys.modules, module, None)  # makes `import module` fail
    with pytest.raises(MissingDependencyError, match=r"pip install 'bdtrack\[export\]'"):
        Tracker.from_net(net, TrackConfig(), backend=backend, export_dir=export_dir)


def test_track_cli_runs_an_exported_backend_from_the_cache(tmp_path, monkeypatch, capsys):
    from bdtrack.cli.main import main

    monkeypatch.setenv("BDTRACK_CACHE_DIR", str(tmp_path / "cache"))
    args = track_cli_args(tmp_path, 5)
    boxes = []
    for backend in ("torch", "openvino"):
        out = tmp_path / f"{backend}.txt"
        assert main([*args, "--backend", backend, "--boxes", str(out)]) == 0
        boxes.append(np.loadtxt(out, delimiter=",", usecols=range(4)))
    assert "tracked 5 frames" in capsys.readouterr().out
    np.testing.assert_allclose(boxes[1], boxes[0], atol=0.05)
    assert len(list((tmp_path / "cache" / "exports").glob("*/manifest.json"))) == 1
