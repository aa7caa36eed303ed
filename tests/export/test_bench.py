"""The speed benchmark's pieces on a tiny network: one run, one table (the timings themselves are not tested)."""

import argparse
import platform
import shutil
import subprocess

import numpy as np
import pytest
import torch
from tests.conftest import tiny_model_config

from bdtrack.cli.bench import _size
from bdtrack.config import TrackConfig
from bdtrack.evaluation.speed import (
    NO_BF16,
    BenchConfig,
    MovingTargetClip,
    bf16_support,
    box_iou,
    format_table,
    hardware_info,
    physical_cores,
    run_bench,
    spread_exit_gates,
)
from bdtrack.models import build_model
from bdtrack.tracking import Tracker


def test_clip_is_deterministic_and_draws_the_target_where_its_box_says():
    clip = MovingTargetClip(10, (120, 160), (24, 16), seed=3)
    again = MovingTargetClip(10, (120, 160), (24, 16), seed=3)
    np.testing.assert_array_equal(clip.frame(7), again.frame(7))
    x, y, w, h = (int(v) for v in clip.box(7))
    np.testing.assert_array_equal(clip.frame(7)[y : y + h, x : x + w], clip.patch)
    assert clip.box(0) != clip.box(5)


def test_box_iou():
    assert box_iou((0, 0, 10, 10), (0, 0, 10, 10)) == 1.0
    assert box_iou((0, 0, 10, 10), (5, 0, 10, 10)) == pytest.approx(50 / 150)
    assert box_iou((0, 0, 10, 10), (20, 20, 5, 5)) == 0.0


def test_spread_gates_make_exits_vary():
    torch.manual_seed(0)
    net = build_model(tiny_model_config(template_size=128, search_size=256))
    clip = MovingTargetClip(16, (240, 320), (40, 30), seed=1)

    def exits():
        tracker = Tracker.from_net(net, TrackConfig(), backend="torch")
        tracker.initialize(clip.frame(0), clip.box(0))
        return {tracker.track(clip.frame(i)).exit_layer for i in range(1, len(clip))}

    before = exits()  # untrained gates: e ≈ 0.5 everywhere, so (nearly) one depth
    spread_exit_gates(net, clip)
    after = exits()
    assert len(after) >= 3 and len(after) > len(before), (before, after)


def _tiny_bench(tmp_path, bf16):
    """A whole bench run on a tiny network; small peak matmuls (emulated bf16 is slow on CPUs without units)."""
    net = build_model(tiny_model_config())
    cfg = BenchConfig(
        frames=4,
        warmup=1,
        size=(120, 160),
        backends=("torch", "onnxruntime", "openvino"),
        precisions=("fp32", "bf16"),
        policies=("dynamic", "full"),
        sweep=True,
        opencv=("KCF",),
        feature_peers=("correlation", "dcf"),
        export_dir=str(tmp_path / "export"),
        peak_size=128,
        peak_repeats=2,
        bf16=bf16,
    )
    return run_bench(net, cfg)


def test_one_run_gives_one_table_with_every_row(tmp_path):
    result = _tiny_bench(tmp_path, bf16="yes")
    names = [r["name"] for r in result["rows"]]
    assert names[:4] == ["torch fp32 dynamic", "torch fp32 full", "torch bf16 dynamic", "torch bf16 full"]
    peers = ["KCF", "correlation (no tracking training, features in torch)"]
    assert "openvino bf16 fixed:2" in names and names[-3:] == [
        *peers,
        "dcf (no tracking training, features in openvino)",
    ]
    dcf = result["rows"][-1]
    assert dcf["track_ms"]["n"] == 4 and dcf["fps"] > 0 and "exit_mean" not in dcf
    # The filter's re-detection: one whole-frame search timed, and the share of frames it was lost on.
    assert dcf["whole_frame_search_ms"] > 0 and 1 <= dcf["whole_frame_tiles"] <= 3
    assert 0.0 <= dcf["redetect_share"] <= 1.0
    assert "whole_frame_search_ms" not in result["rows"][-2]  # the correlation baseline never re-detects
    searches = next(line for line in format_table(result).splitlines() if line.startswith("one whole-frame"))
    assert f"dcf (no tracking training, features in openvino) {dcf['whole_frame_search_ms']:.1f} ms (" in searches
    rows = {r["name"]: r for r in result["rows"]}
    assert "iou_vs_torch_fp32" not in rows["KCF"]  # the peers are not compared with one another
    assert "no bf16 kernels" in rows["onnxruntime bf16 full"]["error"]
    ov = rows["openvino fp32 full"]
    assert ov["track_ms"]["n"] == 4 and ov["exit_hist"] == {"6": 4} and ov["requests_per_frame"] == 1
    assert ov["net_ms"]["median"] <= ov["track_ms"]["median"] and ov["fps"] > 0
    assert ov["iou_vs_torch_fp32"] > 0.99 and ov["same_exit_vs_torch_fp32"] == 1.0
    assert set(result["matmul_peak_tflops"]) == {"torch_fp32", "torch_bf16", "openvino_fp32", "openvino_bf16"}
    # By hand, for 4 + 16 tokens of width 32 and a 4×4 head map: patch embedding 20·(3·16²)·32, each block
    # 12·20·32² + 2·20²·32 (qkv, proj, mlp; q·kᵀ and attn·v), each gate passed 20, the three head towers
    # 16·9·(32·32 + 32·16 + 16·8 + 8·4) each plus 16·4·(1 + 2 + 2) for their 1×1 closing convs.
    patch, block, gate, head = 20 * 768 * 32, 12 * 20 * 32**2 + 2 * 20**2 * 32, 20, 3 * 16 * 9 * 1696 + 16 * 4 * 5
    expected = {str(k): (patch + k * block + (k - 2) * gate + head) / 1e9 for k in range(2, 7)}
    assert result["gmacs_by_depth"] == pytest.approx(expected, rel=1e-12)
    table = format_table(result)
    assert table.count("\n| ") == len(result["rows"]) + 1  # header + one line per row
    assert "AMX-bf16" in table and "n/a: no bf16 kernels" in table


def test_a_runtime_without_bf16_has_its_bf16_rows_skipped_with_the_reason(tmp_path):
    result = _tiny_bench(tmp_path, bf16="no")
    rows = {r["name"]: r for r in result["rows"]}
    for backend in ("torch", "openvino"):
        for policy in ("dynamic", "full"):
            row = rows[f"{backend} bf16 {policy}"]
            assert row["error"] == NO_BF16[backend] and "track_ms" not in row
    assert "no bf16 kernels" in rows["onnxruntime bf16 full"]["error"]
    assert "openvino fp32 fixed:2" in rows and not any("bf16 fixed" in name for name in rows)
    assert rows["openvino fp32 full"]["fps"] > 0 and "compiled_as" not in rows["openvino fp32 full"]
    assert set(result["matmul_peak_tflops"]) == {"torch_fp32", "openvino_fp32"}
    assert result["bf16_timed"] == {"torch": False, "openvino": False}
    table = format_table(result)
    assert "n/a: skipped: PyTorch has no fast bf16 kernels" in table and "--bf16 yes times it anyway" in table


def _lscpu() -> dict[str, str]:
    """``lscpu``'s fields: the machine as util-linux sees it, not as our code reads /proc/cpuinfo."""
    lscpu = shutil.which("lscpu")
    if platform.machine() != "x86_64" or lscpu is None:
        pytest.skip("needs lscpu on an x86-64 machine")
    text = subprocess.run([lscpu], capture_output=True, text=True, check=True, env={"LC_ALL": "C"}).stdout
    return {k.strip(): v.strip() for k, _, v in (line.partition(":") for line in text.splitlines())}


def test_bf16_modes():
    assert bf16_support("yes") == {"torch": True, "openvino": True}
    assert bf16_support("no") == {"torch": False, "openvino": False}
    with pytest.raises(ValueError, match="bf16 'maybe' is not one of auto, yes, no"):
        bf16_support("maybe")


def test_bf16_auto_follows_the_cpu_flags():
    # oneDNN's bf16 kernels need AVX-512 (core: F, BW, VL, DQ) or AVX2-VNNI-2; OpenVINO computes in bf16 with
    # AVX512_BF16 or AMX-BF16.
    flags = set(_lscpu()["Flags"].split())
    auto = bf16_support("auto")
    assert auto["openvino"] == bool(flags & {"avx512_bf16", "amx_bf16"})
    if {"avx512f", "avx512bw", "avx512vl", "avx512dq"} <= flags:
        assert auto["torch"]
    elif not flags & {"avx512f", "avx_ne_convert", "amx_bf16"}:
        assert not auto["torch"]


def test_hardware_info_names_the_cpu():
    cpu = _lscpu()
    info = hardware_info()
    assert info["cpu_model"] == cpu["Model name"] and info["cpu_count"] == int(cpu["CPU(s)"])
    assert info["cores"] == int(cpu["Core(s) per socket"]) * int(cpu["Socket(s)"])
    flags = set(cpu["Flags"].split())
    assert (info["amx_bf16"], info["avx512_bf16"]) == ("amx_bf16" in flags, "avx512_bf16" in flags)
    assert info["int8_dot"] == bool(flags & {"avx512_vnni", "avx_vnni", "amx_int8"})
    assert info["hypervisor"] == ("Hypervisor vendor" in cpu)
    assert info["bf16"] == bf16_support("auto")


def test_physical_cores_count_every_socket():
    def processor(n, socket, core):
        return f"processor\t: {n}\nphysical id\t: {socket}\ncore id\t\t: {core}\nflags\t\t: fpu\n"

    # Two sockets of two cores with two hyperthreads each: core ids 0 and 1 repeat on both sockets.
    layout = [(0, 0), (0, 1), (1, 0), (1, 1)] * 2
    text = "\n".join(processor(n, s, c) for n, (s, c) in enumerate(layout))
    assert physical_cores(text) == 4
    assert physical_cores(processor(0, 0, 3)) == 1
    assert physical_cores("processor\t: 0\nflags\t\t: fpu\n") == 0  # no core ids (some VMs, Arm)


def test_size_option():
    assert _size("1280x720") == (720, 1280)
    with pytest.raises(argparse.ArgumentTypeError, match="WIDTHxHEIGHT"):
        _size("720p")


def test_a_cnn_stem_gets_its_own_row():
    from bdtrack.config import ModelConfig
    from bdtrack.evaluation.speed import time_cnn_stem
    from bdtrack.models import build_model

    net = build_model(ModelConfig(stem="efficientnet_lite0", template_size=32, search_size=64, depth=2, n_enf=1))
    row = time_cnn_stem(net.eval(), frames=3, warmup=1)
    assert row.backend == "torch" and "CNN stem" in row.name and len(row.track_ms) == 3
    summary = row.summary()
    assert summary["track_ms"]["median"] == sorted(row.track_ms)[1] and summary["track_ms"]["n"] == 3
    assert summary["fps"] == pytest.approx(1000 / sorted(row.track_ms)[1]) and "exit_hist" not in summary


def test_rows_say_how_often_redetection_ran_and_time_one_whole_frame_search(tmp_path):
    net = build_model(tiny_model_config())

    def bench(*overrides):
        cfg = BenchConfig(
            frames=3, warmup=1, size=(360, 640), backends=("torch",), precisions=("fp32",), policies=("full",),
            sweep=False, opencv=(), feature_peers=(), peak_size=64, peak_repeats=1, track_overrides=overrides,
        )  # fmt: skip
        return run_bench(net, cfg)

    # Always lost (every score is below 1): every timed frame re-detects; never lost: none does.
    tiles = "redetect_search=tiles"
    lost, held = bench("lost_threshold=1.0", "uncertain_threshold=1.0", tiles), bench("lost_threshold=0.0", tiles)
    assert lost["rows"][0]["redetect_share"] == 1.0 and held["rows"][0]["redetect_share"] == 0.0
    # The peak share is of one-pass frames: none here when every frame searched the whole frame.
    assert "peak_share" not in lost["rows"][0] and held["rows"][0]["peak_share"] > 0
    assert lost["track_overrides"] == ["lost_threshold=1.0", "uncertain_threshold=1.0", tiles]
    # The clip's 64×48 target: search side ceil(4·sqrt(64·48)) = 222 px, tiles overlapping by a quarter
    # (stride 166.5) over 640×360: ceil(418 / 166.5) + 1 = 4 across, ceil(138 / 166.5) + 1 = 2 down.
    row = held["rows"][0]
    assert row["whole_frame_tiles"] == 8 and row["whole_frame_kind"] == "tiles" and row["whole_frame_search_ms"] > 0
    table = format_table(lost)
    assert "(re-detection on 100% of frames)" in table and "torch fp32" in table.split("whole-frame search")[1]
    assert "(8 tiles)" in table
    assert "track overrides: lost_threshold=1.0 uncertain_threshold=1.0 redetect_search=tiles" in table
    # The default searches at the 3 appearance proposals.
    (row,) = bench("lost_threshold=0.0")["rows"]
    assert row["whole_frame_kind"] == "proposals" and row["whole_frame_tiles"] == 3


def test_the_int8_peak_times_an_int8_matmul():
    import openvino as ov
    import openvino.opset13 as ops

    from bdtrack.evaluation.speed import _int8_matmul, matmul_peak

    weights = ops.constant(np.random.default_rng(0).standard_normal((64, 64)).astype(np.float32))
    compiled = ov.Core().compile_model(_int8_matmul(ov, ops, weights, 64), "CPU", {"INFERENCE_PRECISION_HINT": "f32"})
    kinds = {
        (op.get_rt_info()["layerType"].astype(str), op.get_rt_info()["runtimePrecision"].astype(str))
        for op in compiled.get_runtime_model().get_ops()
    }
    assert ("FullyConnected", "u8") in kinds, kinds  # the CPU plugin runs it on u8 activations
    peak = matmul_peak(1, n=128, repeats=1, bf16=(), int8=True)
    assert set(peak) == {"torch_fp32", "openvino_fp32", "openvino_int8"} and peak["openvino_int8"] > 0
