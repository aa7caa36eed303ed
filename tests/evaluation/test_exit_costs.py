"""What a frame costs: head calls in the result files, the run record, MACs per frame from (blocks, heads, gates)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from tests.conftest import tiny_model_config
from tests.evaluation.eval_layouts import moving_square_benchmark

from bdtrack.config import to_dict
from bdtrack.data.benchmarks import BENCHMARKS
from bdtrack.evaluation import report
from bdtrack.evaluation import results as rf
from bdtrack.evaluation.costs import StageMacs, frame_macs, gates_read, mean_frame_macs, stage_macs
from bdtrack.evaluation.runner import Job, TrackerSpec, network_record, run_sequence, weights_fingerprint
from bdtrack.models import build_model
from bdtrack.models.profile import macs_at_depth


class ScriptedTracker:
    """Answers the init box with the given (blocks, head calls) per frame."""

    def __init__(self, script):
        self.script = list(script)

    def initialize(self, frame, box):
        self.box = box

    def track(self, frame):
        from bdtrack.tracking import TrackResult

        layer, heads = self.script.pop(0)
        return TrackResult(self.box, 0.9, layer, head_calls=heads)


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    root = tmp_path_factory.mktemp("frames")
    moving_square_benchmark(root, names=("s",), n=4)
    return tuple(str(root / f"data_seq/UAV123/s/{i:06d}.jpg") for i in (1, 2, 3, 4))


def test_head_calls_are_written_when_a_frame_calls_the_head_twice(tmp_path, frames):
    job = Job("s", frames, (10.0, 10.0, 40.0, 40.0))
    outcome = run_sequence(ScriptedTracker([(8, 2), (12, 6), (9, 3)]), job, tmp_path, kind="bdtrack")
    assert (tmp_path / "s_exit.txt").read_text().split() == ["0", "8", "12", "9"]
    assert (tmp_path / "s_heads.txt").read_text().split() == ["0", "2", "6", "3"]
    assert outcome.mean_exit == pytest.approx(29 / 3) and outcome.mean_head_calls == pytest.approx(11 / 3)
    # A rerun under a one-call policy removes the old file: its absence means one call per frame.
    outcome = run_sequence(ScriptedTracker([(9, 1)] * 3), job, tmp_path, kind="bdtrack")
    assert not (tmp_path / "s_heads.txt").exists() and outcome.mean_head_calls == 1.0


def _record(folder, policy_override, cfg=None, fingerprint=None, name="eval_run.json", kind="bdtrack"):
    record = {"tracker_spec": {"kind": kind, "weights": "w.safetensors", "track_overrides": [policy_override]}}
    if cfg is not None:
        record.update(exit_policy=policy_override.split("=", 1)[1], model_config=to_dict(cfg))
    if fingerprint:
        record["weights_fingerprint"] = fingerprint
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text(json.dumps(record))


def test_run_record_policy_config_and_disagreeing_shards(tmp_path):
    cfg = tiny_model_config()
    _record(tmp_path / "a", "exit_policy=fixed:9")  # an older record: policy from the overrides, no config
    run = rf.read_run_record(tmp_path / "a")
    assert (run.exit_policy, run.model_config, run.network) == ("fixed:9", None, "w.safetensors")
    _record(tmp_path / "b", "exit_policy=patience:2", cfg, "abc", name="eval_run_shard1of2.json")
    _record(tmp_path / "b", "exit_policy=patience:2", cfg, "abc", name="eval_run_shard2of2.json")
    run = rf.read_run_record(tmp_path / "b")
    assert (run.exit_policy, run.model_config, run.network, len(run.files)) == ("patience:2", cfg, "abc", 2)
    _record(tmp_path / "b", "exit_policy=dynamic", cfg, "abc", name="eval_run.json")
    with pytest.raises(ValueError, match=r"eval_run.json and eval_run_shard1of2.json record different exit policy"):
        rf.read_run_record(tmp_path / "b")
    _record(tmp_path / "c", "exit_policy=full", kind="opencv")
    assert rf.read_run_record(tmp_path / "c") is None and rf.read_run_record(tmp_path / "nothing") is None


def test_run_records_with_options_pairs_and_with_typed_fields_are_read_as_one_run(tmp_path):
    """A folder resumed after TrackerSpec's ``options`` pairs became fields holds both layouts of record."""
    cfg = tiny_model_config()
    network = {"exit_policy": "patience:2", "model_config": to_dict(cfg), "weights_fingerprint": "abc"}
    old_spec = {
        "kind": "bdtrack",
        "name": "",
        "weights": "w.safetensors",
        "track_overrides": ["exit_policy=patience:2"],
        "device": "auto",
        "model": "bdtrack_deit_tiny",
        "options": [["precision", "fp32"], ["backend", "openvino"], ["threads", 1]],
    }
    new_spec = to_dict(
        TrackerSpec(weights="w.safetensors", track_overrides=("exit_policy=patience:2",), backend="openvino", threads=1)
    )
    assert "options" not in new_spec and (new_spec["backend"], new_spec["threads"]) == ("openvino", 1)
    (tmp_path / "eval_run_shard1of2.json").write_text(json.dumps({"tracker_spec": old_spec, **network}))
    (tmp_path / "eval_run_shard2of2.json").write_text(json.dumps({"tracker_spec": new_spec, **network}))
    run = rf.read_run_record(tmp_path)
    assert (run.exit_policy, run.weights, run.network, run.model_config) == ("patience:2", "w.safetensors", "abc", cfg)
    assert [Path(f).name for f in run.files] == ["eval_run_shard1of2.json", "eval_run_shard2of2.json"]


def test_network_record_names_policy_config_and_weights(tmp_path):
    from bdtrack.models.checkpoint import save_model

    net = build_model(tiny_model_config()).half().float()  # weights that float16 holds exactly
    full = save_model(net, tmp_path / "w.safetensors")
    half = save_model(net, tmp_path / "h.safetensors", half=True)
    record = network_record(TrackerSpec(weights=str(full), track_overrides=("exit_policy=fixed:4",)))
    assert record["exit_policy"] == "fixed:4" and record["model_config"] == to_dict(net.cfg)
    assert record["weights_fingerprint"] == weights_fingerprint(net)
    # The same weights stored as float16 (and exactly representable there) share the fingerprint.
    assert network_record(TrackerSpec(weights=str(half)))["weights_fingerprint"] == weights_fingerprint(net)
    other = build_model(tiny_model_config())
    assert weights_fingerprint(other) != weights_fingerprint(net)


def test_stage_macs_add_up_to_the_profile_at_every_fixed_depth():
    cfg = tiny_model_config()  # 6 blocks, n_enf 2
    net = build_model(cfg).eval()
    stages = stage_macs(cfg)
    assert stages.gate == 4 + 16  # Linear(K, 1) over the first channel of K = 4 template + 16 search tokens
    for k in range(1, cfg.depth + 1):
        # fixed:k scores the gates in front of blocks n_enf … k − 1 (a by-product of the PyTorch forward)
        assert frame_macs(cfg, k, 1, max(k - cfg.n_enf, 0)) == macs_at_depth(net, k)[0], k


def test_stage_macs_of_candidate_elimination_add_up_to_the_profile():
    cfg = tiny_model_config(ce_blocks=(2, 4), ce_keep_ratio=0.5)  # 16 search tokens → 8 → 4
    net = build_model(cfg).eval()
    stages = stage_macs(cfg)
    assert stages.blocks[0] == stages.block and stages.blocks[2] < stages.blocks[1] < stages.block
    for k in range(1, cfg.depth + 1):
        assert frame_macs(cfg, k, 1, max(k - cfg.n_enf, 0)) == macs_at_depth(net, k)[0], k
    # One frame at 3 blocks (dynamic reads 2 gates, the forward of fixed:3 scored 1), one at 6 (4 and 4);
    # a gate is 20 MACs (4 + 16 tokens).
    want = (macs_at_depth(net, 3)[0] + 20 + macs_at_depth(net, 6)[0]) / 2
    assert mean_frame_macs(cfg, "dynamic", {3: 1, 6: 1}) == pytest.approx(want)


def test_frame_macs_of_a_patience_forward_count_every_head_call():
    from torch.nn.attention import SDPBackend, sdpa_kernel
    from torch.utils.flop_counter import FlopCounterMode

    cfg = tiny_model_config()
    net = build_model(cfg).eval()
    z, x = torch.randn(1, 3, 32, 32), torch.randn(1, 3, 64, 64)
    with torch.inference_mode(), sdpa_kernel(SDPBackend.MATH), FlopCounterMode(display=False) as counter:
        out = net(z, x, policy="patience:1")
    layer, heads = int(out["exit_layer"][0]), int(out["head_calls"][0])
    assert heads >= 2
    scored = min(layer + 1, cfg.depth) - cfg.n_enf  # the forward scores a gate at every depth it checks
    assert frame_macs(cfg, layer, heads, scored) == counter.get_total_flops() // 2


def test_gates_read_and_mean_macs_by_hand():
    cfg = tiny_model_config()  # gates in front of blocks 2..5
    assert gates_read("dynamic", np.array([2, 3, 5, 6]), cfg).tolist() == [1, 2, 4, 4]
    assert gates_read("patience:2", np.array([2, 6]), cfg).tolist() == [0, 0]
    assert gates_read("dynamic", 4, tiny_model_config(deem=False)) == 0
    s = stage_macs(cfg)
    assert StageMacs(10, 100, 1, 1000).frame(3, 2, 4) == 10 + 300 + 2000 + 4
    # Two frames at 3 blocks (2 gates read), one at 6 (4 gates): means 4 blocks, 8/3 gates, 1.5 heads.
    got = mean_frame_macs(cfg, "dynamic", {3: 2, 6: 1}, 1.5)
    assert got == pytest.approx(s.embed + 4 * s.block + 1.5 * s.head + 8 / 3 * s.gate)


def test_analyze_scores_head_calls_and_gmacs(tmp_path):
    root = tmp_path / "bench"
    gt = moving_square_benchmark(root, n=4)
    sequences = BENCHMARKS["uav123"].load(root, "UAV123")
    cfg = tiny_model_config()
    folder = tmp_path / "results" / "pabee" / "uav123"
    heads = {"square_a": [0, 2, 4, 3], "square_b": [0, 5, 5, 5]}
    for i, (name, boxes) in enumerate(gt.items()):
        rf.write_sequence(
            folder, name, boxes, [0.01] * 4, exits=[0, 3, 5, 4] if i == 0 else [0, 6, 6, 6], heads=heads[name]
        )
    _record(folder, "exit_policy=patience:1", cfg, "f00d")
    (found,) = report.discover([tmp_path / "results"], ["uav123"])
    score = report.score_results(found, sequences)
    assert score.exits.mean == pytest.approx(5.0) and score.exits.head_calls == pytest.approx(24 / 6)
    assert score.exits.per_sequence == {"square_a": pytest.approx(4.0), "square_b": pytest.approx(6.0)}
    s = stage_macs(cfg)
    assert score.gmacs == pytest.approx((s.embed + 5 * s.block + 4 * s.head) / 1e9)  # patience reads no gate
    assert f"| {score.gmacs:.3f} |" in report.markdown_detail([score], "uav123")
    assert report.as_json([score])["pabee"]["uav123"]["exit_policy"] == "patience:1"
