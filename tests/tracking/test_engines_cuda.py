"""The CUDA-graph engine's code path, run eagerly on the CPU, against the PyTorch tracker; captured on a GPU."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch
from tests.export.export_nets import eliminating_net, test_clip, varied_exit_net

from bdtrack.config import TrackConfig
from bdtrack.evaluation.speed import box_iou
from bdtrack.tracking import Tracker
from bdtrack.tracking.engines_cuda import CudaGraphRuntime, cuda_graph_engine

SCRIPT = Path(__file__).parents[2] / "benchmarks" / "gpu_cuda_graphs.py"


@pytest.fixture(scope="module")
def net():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield varied_exit_net()
    torch.set_num_threads(threads)


def _run(tracker, clip):
    tracker.initialize(clip.frame(0), clip.box(0))
    results = [tracker.track(clip.frame(i)) for i in range(1, len(clip))]
    return [r.box for r in results], [r.exit_layer for r in results]


@pytest.mark.parametrize(("policy", "speculate"), [("dynamic", True), ("dynamic", False), ("full", True)])
def test_cpu_path_tracks_like_the_pytorch_tracker(net, policy, speculate):
    clip = test_clip(12)
    ref_boxes, ref_layers = _run(Tracker.from_net(net, TrackConfig(exit_policy=policy), backend="torch"), clip)
    engine = cuda_graph_engine(net, "cpu", "fp32", policy, speculate=speculate)
    assert engine.runtime.graphs is False
    engine.prepare()
    boxes, layers = _run(Tracker(engine, TrackConfig(exit_policy=policy), 128, 256), clip)
    if policy == "dynamic":
        assert len(set(ref_layers)) >= 3, f"the gates should make exits vary; got {ref_layers}"
    assert layers == ref_layers
    assert min(box_iou(a, b) for a, b in zip(boxes, ref_boxes, strict=True)) >= 0.99
    if speculate and policy == "dynamic":
        assert engine.stats["hits"] > 0 and engine.stats["early"] + engine.stats["late"] > 0


@pytest.mark.parametrize("speculate", [True, False])
def test_cpu_path_under_candidate_elimination_tracks_like_the_pytorch_tracker(speculate):
    net = eliminating_net()
    clip = test_clip(12)
    ref_boxes, ref_layers = _run(Tracker.from_net(net, TrackConfig(), backend="torch"), clip)
    engine = cuda_graph_engine(net, "cpu", "fp32", speculate=speculate)
    engine.prepare()
    boxes, layers = _run(Tracker(engine, TrackConfig(), 128, 256), clip)
    assert len(set(ref_layers)) >= 2 and layers == ref_layers
    assert min(box_iou(a, b) for a, b in zip(boxes, ref_boxes, strict=True)) >= 0.99


def test_graphs_need_a_cuda_device(net):
    with pytest.raises(ValueError, match="CUDA graphs need a CUDA device; device 'cpu' was given"):
        CudaGraphRuntime(net, "cpu", "fp16", graphs=True)
    with pytest.raises(ValueError, match="precision 'int8' is not one of fp32, fp16, bf16"):
        CudaGraphRuntime(net, "cpu", "int8")


def test_benchmark_script_runs_its_cpu_check(tmp_path, capsys):
    from bdtrack.models.checkpoint import save_model

    spec = importlib.util.spec_from_file_location("gpu_cuda_graphs", SCRIPT)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    weights = save_model(varied_exit_net(), tmp_path / "varied.safetensors")
    args = ["--weights", str(weights), "--device", "cpu", "--frames", "4", "--warmup", "1", "--size", "320x240"]
    assert script.main([*args, "--precisions", "fp32", "--policies", "dynamic", "--threads", "1"]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("device cpu (cpu); CUDA graphs off; ")
    rows = [line for line in printed.splitlines() if line.startswith("| ")]
    assert [r.split(" | ")[0] for r in rows[1:]] == ["| eager fp32 dynamic", "| pieces fp32 dynamic"]
    assert "1.000 / 100%" in rows[2]


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("precision", ["fp32", "fp16"])
def test_captured_graphs_give_the_eager_answer(net, precision):
    clip = test_clip(12)
    eager = cuda_graph_engine(net, "cuda", precision, graphs=False)
    graphs = cuda_graph_engine(net, "cuda", precision, graphs=True)
    graphs.prepare()
    ref = _run(Tracker(eager, TrackConfig(), 128, 256), clip)
    got = _run(Tracker(graphs, TrackConfig(), 128, 256), clip)
    assert got[1] == ref[1]
    np.testing.assert_allclose(np.asarray(got[0]), np.asarray(ref[0]), atol=1e-3)
