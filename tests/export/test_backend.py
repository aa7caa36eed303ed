"""``backend="auto"``: OpenVINO when it is installed and the network exports, else PyTorch, with the reason."""

import dataclasses
import sys

import numpy as np
import pytest
import torch
from tests.conftest import tiny_model_config
from tests.export.export_nets import test_clip, track_cli_args

from bdtrack.config import TrackConfig
from bdtrack.evaluation.speed import box_iou
from bdtrack.models import build_model
from bdtrack.tracking import Tracker
from bdtrack.tracking.engine import TorchEngine
from bdtrack.tracking.engines_export import ExportedEngine, cache_root
from bdtrack.tracking.engines_openvino import OpenVinoGraphs


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(3)
    return build_model(tiny_model_config()).eval()


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("BDTRACK_CACHE_DIR", str(tmp_path))
    return cache_root()


def _boxes(tracker, clip):
    tracker.initialize(clip.frame(0), clip.box(0))
    return [tracker.track(clip.frame(i)).box for i in range(1, len(clip))]


def test_auto_picks_openvino_when_it_is_installed_and_says_why(net, cache, caplog):
    with caplog.at_level("INFO", logger="bdtrack.tracking.backend"):
        tracker = Tracker.from_net(net)
    assert isinstance(tracker.engine, ExportedEngine) and isinstance(tracker.engine.runtime, OpenVinoGraphs)
    choice = tracker.backend
    assert (choice.backend, choice.requested) == ("openvino", "auto")
    folder = tracker.engine.manifest.root
    assert folder.parent == cache and folder.name.endswith("-onnx")
    assert choice.reason == f"OpenVINO is installed, the fastest CPU backend; exported the network to {folder}"
    assert choice.describe() == f"backend openvino (auto: {choice.reason})"
    assert [r.getMessage() for r in caplog.records] == [choice.describe()]
    clip = test_clip(4)
    ref = _boxes(Tracker.from_net(net, backend="torch"), clip)
    assert min(box_iou(a, b) for a, b in zip(_boxes(tracker, clip), ref, strict=True)) >= 0.99


def test_auto_runs_pytorch_when_openvino_cannot_be_imported(net, cache, monkeypatch, caplog):
    monkeypatch.setitem(sys.modules, "openvino", None)  # `import openvino` raises ImportError
    with caplog.at_level("INFO", logger="bdtrack.tracking.backend"):
        tracker = Tracker.from_net(net)
    assert type(tracker.engine) is TorchEngine
    assert tracker.backend.backend == "torch"
    assert tracker.backend.reason == (
        "the Python package 'openvino' is not installed (for openvino: pip install 'bdtrack[export]')"
    )
    assert caplog.records[-1].getMessage() == f"backend torch (auto: {tracker.backend.reason})"
    assert not cache.exists()  # refused before exporting


def test_auto_runs_pytorch_when_the_export_fails(net, cache, monkeypatch, caplog):
    def broken_export(*args, **kwargs):
        raise RuntimeError("Unsupported: ONNX export of operator foo")

    monkeypatch.setattr(torch.onnx, "export", broken_export)
    with caplog.at_level("INFO", logger="bdtrack.tracking.backend"):
        tracker = Tracker.from_net(net)
    assert type(tracker.engine) is TorchEngine
    assert tracker.backend.reason == "openvino could not export or compile the network (RuntimeError; see the warning)"
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert warned == [
        "backend auto: openvino cannot run this network, PyTorch runs it: Unsupported: ONNX export of operator foo"
    ]


@pytest.mark.parametrize(
    ("options", "reason"),
    [
        ({"precision": "fp16"}, "precision fp16 runs in PyTorch only"),
        (
            {"config": TrackConfig(exit_policy="patience:2")},
            "exit policy 'patience:2' runs the head at every depth, which only PyTorch offers",
        ),
    ],
)
def test_auto_keeps_pytorch_for_what_only_pytorch_runs(net, cache, options, reason):
    tracker = Tracker.from_net(net, **options)
    assert type(tracker.engine) is TorchEngine and tracker.backend.reason == reason
    assert not cache.exists()


def test_backend_torch_is_pytorch_and_exports_nothing(net, cache):
    tracker = Tracker.from_net(net, backend="torch")
    assert type(tracker.engine) is TorchEngine
    assert (tracker.backend.backend, tracker.backend.requested, tracker.backend.describe()) == (
        "torch",
        "torch",
        "backend torch",
    )
    assert not cache.exists()


def test_the_export_cache_is_reused_and_keyed_by_weights_and_config(net, cache, caplog):
    first = Tracker.from_net(net).engine.manifest.root
    stamp = (first / "manifest.json").stat().st_mtime_ns
    with caplog.at_level("INFO", logger="bdtrack.tracking.engines_export"):
        again = Tracker.from_net(net, precision="bf16")  # a compile-time choice: the same graphs
    assert again.engine.manifest.root == first and (first / "manifest.json").stat().st_mtime_ns == stamp
    assert not [r for r in caplog.records if r.getMessage().startswith("exporting")]
    assert again.backend.reason.endswith(f"export reused from {first}")
    other_weights = build_model(tiny_model_config()).eval()
    other_weights.load_state_dict(net.state_dict())
    with torch.no_grad():
        other_weights.box_head.conv5_ctr.bias.add_(1.0)
    other_config = build_model(tiny_model_config(exit_eps=0.1)).eval()
    other_config.load_state_dict(net.state_dict())
    folders = {Tracker.from_net(n).engine.manifest.root for n in (other_weights, other_config)}
    assert len(folders | {first}) == 3
    assert sorted(p.name for p in cache.iterdir()) == sorted(p.name for p in folders | {first})


def test_track_cli_prints_the_backend_it_chose(tmp_path, cache, monkeypatch, capsys):
    from bdtrack.cli.main import main

    args = track_cli_args(tmp_path, 3)
    assert main([*args, "--threads", "1"]) == 0
    printed = capsys.readouterr().out
    assert "backend openvino (auto: OpenVINO is installed, the fastest CPU backend; exported the network to" in (
        printed
    )
    monkeypatch.setitem(sys.modules, "openvino", None)
    assert main([*args, "--threads", "1"]) == 0
    assert "backend torch (auto: the Python package 'openvino' is not installed" in capsys.readouterr().out
    assert main([*args, "--threads", "1", "--backend", "torch", "--precision", "fp32"]) == 0
    assert "backend torch, precision fp32\n" in capsys.readouterr().out


def test_eval_resolves_auto_once_for_its_workers(net, cache, tmp_path):
    from bdtrack.cli.eval import resolve_backend
    from bdtrack.evaluation.runner import TrackerSpec
    from bdtrack.models.checkpoint import save_model

    weights = save_model(net, tmp_path / "w.safetensors")
    spec = TrackerSpec("bdtrack", "", str(weights), (), "cpu", backend="auto", threads=1)
    resolved, line = resolve_backend(spec)
    assert resolved == dataclasses.replace(spec, backend="openvino")
    assert line.startswith("backend openvino (auto: OpenVINO is installed")
    assert resolve_backend(resolved) == (resolved, "backend openvino")
    assert resolve_backend(TrackerSpec("opencv", "kcf")) == (TrackerSpec("opencv", "kcf"), None)
    np.testing.assert_equal(len(list(cache.iterdir())), 1)


def test_the_environment_can_name_the_backend_of_auto(net, cache, monkeypatch):
    monkeypatch.setenv("BDTRACK_BACKEND", "torch")
    tracker = Tracker.from_net(net, TrackConfig())
    assert isinstance(tracker.engine, TorchEngine)
    assert "BDTRACK_BACKEND=torch" in tracker.backend.reason
    monkeypatch.setenv("BDTRACK_BACKEND", "tensorrt")
    with pytest.raises(ValueError, match="BDTRACK_BACKEND='tensorrt'"):
        Tracker.from_net(net, TrackConfig())


@pytest.fixture
def bf16_units(monkeypatch):
    """Sets what the CPU answers to the two bf16 questions (OpenVINO's capabilities, PyTorch's oneDNN)
    and whether it has int8 dot products (VNNI; default yes)."""

    def answer(has: bool, vnni: bool = True) -> None:
        monkeypatch.setattr("bdtrack.export.openvino.cpu_bf16", lambda core=None: has)
        monkeypatch.setattr("bdtrack.utils.env.torch_cpu_bf16", lambda: has)
        monkeypatch.setattr("bdtrack.export.quantize.cpu_has_vnni", lambda: vnni)

    return answer


def test_precision_auto_is_bf16_on_bf16_units_else_int8_else_fp32(bf16_units, monkeypatch):
    from bdtrack.tracking.backend import auto_precision

    cpu = torch.device("cpu")
    bf16_units(True)
    assert [auto_precision(cpu, b)[0] for b in ("auto", "openvino", "torch", "onnxruntime")] == [
        "bf16",
        "bf16",
        "bf16",
        "int8",
    ]
    assert auto_precision(torch.device("cuda"), "auto") == ("fp32", "the network runs on cuda")
    bf16_units(False)
    assert [auto_precision(cpu, b)[0] for b in ("auto", "openvino", "torch", "onnxruntime")] == [
        "int8",
        "int8",
        "fp32",
        "int8",
    ]
    # Without int8 dot products (an AVX2 CPU without VNNI) int8 is no faster than fp32: fp32 everywhere.
    bf16_units(False, vnni=False)
    for backend in ("auto", "openvino", "torch", "onnxruntime"):
        precision, why = auto_precision(cpu, backend)
        assert precision == "fp32" and why.endswith("nor int8 dot products (VNNI, AMX-int8): int8 is not faster")
    bf16_units(False)
    monkeypatch.setitem(sys.modules, "nncf", None)
    assert auto_precision(cpu, "openvino")[0] == "fp32"
    assert auto_precision(cpu, "auto")[0] == "int8"  # ONNX Runtime quantises
    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    precision, why = auto_precision(cpu, "auto")
    assert precision == "fp32" and "neither NNCF with OpenVINO nor ONNX Runtime" in why


def test_a_tracker_says_which_precision_auto_chose(net, bf16_units, cache):
    bf16_units(True)
    tracker = Tracker.from_net(net, precision="auto", backend="torch")
    assert tracker.engine.precision == "bf16"
    assert (
        tracker.backend.describe_precision() == "precision bf16 (auto: this CPU has bf16 units (AMX or AVX-512-bf16))"
    )
    bf16_units(False)
    tracker = Tracker.from_net(net, precision="auto", backend="torch")
    assert tracker.engine.precision == "fp32" and tracker.backend.precision == "fp32"
    assert "PyTorch runs no int8" in tracker.backend.describe_precision()
    asked = Tracker.from_net(net, precision="fp32", backend="torch").backend
    assert (asked.precision, asked.describe_precision()) == ("fp32", "precision fp32")
    with pytest.raises(ValueError, match="precision 'int4' is not one of auto, fp32"):
        Tracker.from_net(net, precision="int4", backend="torch")


def test_auto_int8_without_a_runtime_that_exports_runs_pytorch_fp32(net, bf16_units, cache, monkeypatch):
    bf16_units(False)
    monkeypatch.setitem(sys.modules, "openvino", None)
    monkeypatch.setitem(sys.modules, "onnxruntime.quantization", None)  # ONNX Runtime there, its quantiser not
    tracker = Tracker.from_net(net, precision="auto")
    assert tracker.backend.backend == "torch" and tracker.engine.precision == "fp32"
    assert tracker.backend.describe_precision().endswith(
        "int8 needs an export, which could not run: PyTorch runs fp32)"
    )
