"""The runner end to end on a tiny UAV123-layout benchmark: files, reruns, failures, shards, CLI, analysis."""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
from typing import ClassVar

import numpy as np
import pytest
from tests.evaluation.eval_layouts import moving_square_benchmark

from bdtrack.data.benchmarks import BENCHMARKS
from bdtrack.evaluation.runner import (
    Job,
    TrackerSpec,
    build_tracker,
    evaluate,
    make_job,
    parse_shard,
    run_sequence,
    shard,
)


def cli(module: str, argv: list[str]) -> int:
    """Runs one of our subcommands through its own parser, as ``bdtrack`` does."""
    parser = argparse.ArgumentParser(prog="bdtrack")
    importlib.import_module(module).add_parser(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.fixture
def bench(tmp_path):
    root = tmp_path / "bench"
    gt = moving_square_benchmark(root, n=20)
    return root, gt


def uav123(root):
    return BENCHMARKS["uav123"].load(root, "UAV123")


def lines(path):
    return path.read_text().splitlines()


def test_opencv_peer_writes_pytracking_files(tmp_path, bench):
    root, gt = bench
    out = tmp_path / "res" / "opencv-kcf" / "uav123"
    summary = evaluate(uav123(root), TrackerSpec("opencv", "kcf"), out, dataset="uav123", progress=False)
    assert [o.status for o in summary.outcomes] == ["done", "done"] and summary.frames == 40
    for name, boxes in gt.items():
        rows = lines(out / f"{name}.txt")
        assert len(rows) == 20 and rows[0] == ",".join(f"{v:g}" for v in boxes[0])  # frame 1 = init box
        times = np.loadtxt(out / f"{name}_time.txt")
        assert times.shape == (20,) and (times > 0).all() and times.sum() < 5
        assert np.loadtxt(out / f"{name}_fallback.txt").shape == (20,)
        assert not (out / f"{name}_exit.txt").exists()
    assert summary.fps > 10


def test_rerun_skips_finished_sequences(tmp_path, bench):
    root, _ = bench
    out = tmp_path / "res"
    evaluate(uav123(root), TrackerSpec("opencv", "mosse"), out, progress=False)
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    again = evaluate(uav123(root), TrackerSpec("opencv", "mosse"), out, progress=False)
    assert [o.status for o in again.outcomes] == ["skipped", "skipped"]
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    (out / "square_b.txt").unlink()  # an unfinished sequence runs again
    third = evaluate(uav123(root), TrackerSpec("opencv", "mosse"), out, progress=False)
    assert {o.name: o.status for o in third.outcomes} == {"square_a": "skipped", "square_b": "done"}


def test_corrupted_frame_fails_one_sequence_and_the_other_finishes(tmp_path, bench, capsys):
    root, _ = bench
    bad = root / "data_seq/UAV123/square_b/000007.jpg"
    bad.write_bytes(b"not a jpeg")
    out = tmp_path / "res"
    summary = evaluate(uav123(root), TrackerSpec("opencv", "kcf"), out, progress=False)
    status = {o.name: o for o in summary.outcomes}
    assert status["square_a"].status == "done" and (out / "square_a.txt").is_file()
    assert status["square_b"].status == "failed" and not (out / "square_b.txt").exists()
    assert "000007.jpg in sequence square_b cannot be decoded" in status["square_b"].error
    rc = cli(
        "bdtrack.cli.eval",
        [
            "eval",
            "--dataset",
            "uav123",
            "--root",
            str(root),
            "--tracker",
            "opencv:kcf",
            "--out",
            str(out),
            "--no-progress",
        ],
    )
    assert rc == 1
    printed = capsys.readouterr().out
    assert "1 skipped" in printed and "1 sequence(s) failed" in printed and "square_b: frame 000007.jpg" in printed
    record = json.loads((out / "eval_run.json").read_text())
    assert record["failed"][0]["name"] == "square_b" and record["skipped"] == 1


def test_sequences_that_cannot_start_are_reported(tmp_path, bench):
    root, _ = bench
    seqs = uav123(root)
    seqs[0].boxes[0] = np.nan
    seqs[1].frames = seqs[1].frames[:5]
    summary = evaluate(seqs, TrackerSpec("opencv", "kcf"), tmp_path / "res", progress=False)
    errors = {o.name: o.error for o in summary.failed}
    assert "first ground-truth box" in errors["square_a"] and "5 frames but 20 annotation rows" in errors["square_b"]


class RecordingTracker:
    """A tracker that records what the runner hands it."""

    def __init__(self):
        self.init_box, self.calls = None, []

    def initialize(self, frame, box):
        self.init_box = box

    def track(self, frame):
        from bdtrack.tracking import TrackResult

        self.calls.append(frame.shape)
        return TrackResult(self.init_box, 1.0, 0)


def test_tracker_sees_frames_and_the_init_box_only(tmp_path, bench):
    root, gt = bench
    seq = uav123(root)[0]
    job = make_job(seq)
    assert set(vars(job)) == {"name", "frames", "init_box"} and job.init_box == tuple(gt[seq.name][0])
    tracker = RecordingTracker()
    outcome = run_sequence(tracker, job, tmp_path, kind="other")
    assert outcome.status == "done" and tracker.init_box == job.init_box
    assert tracker.calls == [(120, 160, 3)] * 19


def test_int_results_are_truncated_and_tab_separated(tmp_path):
    frames_dir = tmp_path / "f"
    moving_square_benchmark(frames_dir, names=("s",), n=3)
    frames = tuple(str(frames_dir / f"data_seq/UAV123/s/{i:06d}.jpg") for i in (1, 2, 3))
    job = Job("s", frames, (10.9, 20.5, 30.99, 40.0))
    run_sequence(RecordingTracker(), job, tmp_path / "res", kind="other", integer=True)
    assert lines(tmp_path / "res/s.txt") == ["10\t20\t30\t40"] * 3


def test_shards_partition_the_benchmark(bench):
    root, _ = bench
    more = uav123(root)
    for extra in range(5):
        clone = uav123(root)[extra % 2]
        clone.name = f"extra{extra}"
        clone.boxes = clone.boxes[: 3 + extra]
        more.append(clone)
    names = [s.name for s in more]
    for n in (1, 2, 3, 4):
        parts = [[s.name for s in shard(more, i, n)] for i in range(1, n + 1)]
        flat = [x for p in parts for x in p]
        assert sorted(flat) == sorted(names) and len(flat) == len(set(flat))
        assert parts == [[s.name for s in shard(more, i, n)] for i in range(1, n + 1)]  # deterministic
    assert parse_shard("2/4") == (2, 4)
    for bad in ("0/4", "5/4", "1-4", "a/b"):
        with pytest.raises(ValueError, match="--shard"):
            parse_shard(bad)


def test_two_workers_give_the_same_results_as_one(tmp_path, bench):
    root, _ = bench
    one = evaluate(uav123(root), TrackerSpec("opencv", "medianflow"), tmp_path / "one", progress=False)
    two = evaluate(
        uav123(root), TrackerSpec("opencv", "medianflow"), tmp_path / "two", workers=2, threads=1, progress=False
    )
    assert len(one.done) == len(two.done) == 2
    for name in ("square_a", "square_b"):
        assert lines(tmp_path / "one" / f"{name}.txt") == lines(tmp_path / "two" / f"{name}.txt")


def test_bdtrack_and_peers_end_to_end_with_analysis(tmp_path, capsys):
    """BDTrack (untrained: frames kept tiny) and CSRT through the CLI, then bdtrack analyze."""
    import torch

    torch.set_num_threads(1)
    root = tmp_path / "bench"
    moving_square_benchmark(root, n=6)
    results = tmp_path / "results"
    rc = cli(
        "bdtrack.cli.eval",
        [
            "eval",
            "--dataset",
            "uav123",
            "--root",
            str(root),
            "--device",
            "cpu",
            "--threads",
            "1",
            "--out",
            str(results / "bdtrack" / "uav123"),
            "--no-progress",
        ],
    )
    assert rc == 0
    exits = np.loadtxt(results / "bdtrack/uav123/square_a_exit.txt")
    assert exits[0] == 0 and ((exits[1:] >= 7) & (exits[1:] <= 12)).all()  # n_enf = 7 blocks at least
    assert "mean executed blocks" in capsys.readouterr().out
    assert (
        cli(
            "bdtrack.cli.eval",
            [
                "eval",
                "--dataset",
                "uav123",
                "--root",
                str(root),
                "--tracker",
                "opencv:csrt",
                "--out",
                str(results / "opencv-csrt" / "uav123"),
                "--int-results",
                "--no-progress",
            ],
        )
        == 0
    )
    out = tmp_path / "analysis"
    assert (
        cli(
            "bdtrack.cli.analyze",
            [
                "analyze",
                str(results),
                "--dataset",
                "uav123",
                "--root",
                str(root),
                "--out",
                str(out),
                "--cle-sequence",
                "square_b",
            ],
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "Convention: bdtrack" in printed and "| bdtrack |" in printed and "| opencv-csrt |" in printed
    scores = json.loads((out / "scores.json").read_text())
    for tracker in ("bdtrack", "opencv-csrt"):
        overall = scores[tracker]["uav123"]["overall"]
        assert 0 <= overall["auc"] <= 20 / 21 and 0 <= overall["precision_20"] <= 1
        assert overall["sequences"] == 2 and overall["frames"] == 12
    assert scores["opencv-csrt"]["uav123"]["overall"]["auc"] > 0.5  # CSRT follows the square
    assert scores["bdtrack"]["uav123"]["exits"]["frames"] == 10
    # The run record names the model, so the report knows what a frame costs: between 7 and 12 blocks.
    from bdtrack.config import ModelConfig, from_dict
    from bdtrack.evaluation.costs import frame_macs

    record = json.loads((results / "bdtrack/uav123/eval_run.json").read_text())
    assert record["exit_policy"] == "dynamic" and len(record["weights_fingerprint"]) == 16
    model = from_dict(ModelConfig, record["model_config"])
    gmacs = scores["bdtrack"]["uav123"]["gmacs_per_frame"]
    assert frame_macs(model, 7, 1, 1) / 1e9 <= gmacs <= frame_macs(model, 12, 1, 5) / 1e9
    assert scores["opencv-csrt"]["uav123"]["speed"]["fps"] > 0
    assert set(scores["opencv-csrt"]["uav123"]["attributes"]) == {"SV", "FM", "CM", "MB"}
    for png in (
        "uav123_success.png",
        "uav123_precision.png",
        "uav123_MB_success.png",
        "uav123_cle_square_b.png",
        "uav123_exit_depths.png",
    ):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    tex = (out / "table.tex").read_text()
    assert "\\multicolumn{2}{c}{UAV123}" in tex and "opencv-csrt" in tex


def test_backend_and_precision_pass_through_to_from_weights():
    parser = argparse.ArgumentParser()
    importlib.import_module("bdtrack.cli.eval").add_parser(parser.add_subparsers())
    args = parser.parse_args(
        [
            "eval",
            "--dataset",
            "uav123",
            "--backend",
            "torch",
            "--precision",
            "fp32",
            "--exit-policy",
            "full",
            "-o",
            "search_factor=4.5",
        ]
    )
    from bdtrack.cli.eval import tracker_spec
    from bdtrack.cli.options import UsageError

    spec = tracker_spec(args, 1)
    fields = (spec.backend, spec.precision, spec.export_dir, spec.threads, spec.trust_pickle)
    assert fields == ("torch", "fp32", None, 1, False)
    assert spec.track_overrides == ("exit_policy=full", "search_factor=4.5")
    tracker = build_tracker(dataclasses.replace(spec, device="cpu", precision="bf16"))
    assert (tracker.backend.backend, tracker.backend.requested, tracker.engine.precision) == ("torch", "torch", "bf16")
    assert str(tracker.config.exit_policy) == "full" and tracker.config.search_factor == 4.5
    with pytest.raises(ValueError, match="backend 'tensorrt' is not one of auto, torch, onnxruntime, openvino"):
        build_tracker(TrackerSpec(backend="tensorrt"))
    with pytest.raises(ValueError, match="precision 'int4' is not one of auto, fp32, bf16, fp16, int8"):
        build_tracker(TrackerSpec(backend="torch", device="cpu", precision="int4"))
    with pytest.raises(UsageError, match="--weights w given, but --tracker opencv:kcf has no network"):
        tracker_spec(parser.parse_args(["eval", "--dataset", "uav123", "--tracker", "opencv:kcf", "--weights", "w"]), 1)


def _segfault_new_worker(known: set[int], stop) -> None:
    """Sends SIGSEGV (a native crash) to the first child process that is not in ``known``."""
    import multiprocessing
    import os
    import signal
    import time

    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not stop.is_set():
        new = [c for c in multiprocessing.active_children() if c.pid not in known]
        if new:
            os.kill(new[0].pid, signal.SIGSEGV)
            return
        time.sleep(0.005)


def _in_thread(fn, timeout: float = 300):
    """``fn()`` with a deadline: a runner that hangs on a dead worker fails the test instead of the suite."""
    import threading

    box = {}
    thread = threading.Thread(target=lambda: box.update(value=fn()), daemon=True)
    thread.start()
    thread.join(timeout)
    assert not thread.is_alive(), f"evaluate() did not return within {timeout} s"
    return box["value"]


def test_a_native_crash_fails_only_its_sequence(tmp_path):
    import multiprocessing
    import threading

    root = tmp_path / "bench"
    moving_square_benchmark(root, names=("long",), n=150)
    moving_square_benchmark(root, names=("short_a", "short_b"), n=20)
    out = tmp_path / "res"
    known = {c.pid for c in multiprocessing.active_children()}
    stop = threading.Event()
    killer = threading.Thread(target=_segfault_new_worker, args=(known, stop), daemon=True)
    killer.start()
    try:
        # One worker, isolated: the longest sequence runs first and is alone in flight when its worker dies.
        summary = _in_thread(
            lambda: evaluate(uav123(root), TrackerSpec("opencv", "kcf"), out, threads=1, isolate=True, progress=False)
        )
    finally:
        stop.set()
        killer.join()
    assert {o.name: o.status for o in summary.outcomes} == {"long": "failed", "short_a": "done", "short_b": "done"}
    assert "worker process died" in summary.failed[0].error
    assert not (out / "long.txt").exists() and len(lines(out / "short_a.txt")) == 20
    rerun = _in_thread(lambda: evaluate(uav123(root), TrackerSpec("opencv", "kcf"), out, workers=2, progress=False))
    assert {o.name: o.status for o in rerun.outcomes} == {"long": "done", "short_a": "skipped", "short_b": "skipped"}
    assert len(lines(out / "long.txt")) == 150


class _ScriptedPool:
    """Stands in for the standard library's ProcessPoolExecutor: the jobs named in ``crashers`` kill
    their worker, which breaks the pool for every job in flight, as a real pool does."""

    crashers: ClassVar[set[str]] = set()
    widths: ClassVar[list[int]] = []

    def __init__(self, width, mp_context=None, initializer=None, initargs=()):
        self.pending, self.broken = {}, False
        _ScriptedPool.widths.append(width)

    def submit(self, fn, job):
        from concurrent.futures import Future
        from concurrent.futures.process import BrokenProcessPool

        if self.broken:
            raise BrokenProcessPool("a child process terminated abruptly")
        future = Future()
        future.pool = self
        self.pending[future] = job
        return future

    def shutdown(self, wait=True, cancel_futures=False):
        pass


def _scripted_wait(futures, return_when=None):
    from concurrent.futures.process import BrokenProcessPool

    from bdtrack.evaluation.runner import Outcome

    futures = list(futures)
    pool = futures[0].pool
    if any(pool.pending[f].name in _ScriptedPool.crashers for f in futures):
        pool.broken = True
        for f in futures:
            f.set_exception(BrokenProcessPool("a child process terminated abruptly"))
        return set(futures), set()
    first = futures[0]
    first.set_result(Outcome(pool.pending[first].name, "done", 1))
    return {first}, set(futures[1:])


def test_suspects_rerun_alone_and_only_crashers_fail(tmp_path, monkeypatch, caplog):
    from bdtrack.evaluation import runner

    monkeypatch.setattr(runner, "ProcessPoolExecutor", _ScriptedPool)
    monkeypatch.setattr(runner, "wait", _scripted_wait)
    monkeypatch.setattr(_ScriptedPool, "crashers", {"b", "e"})
    monkeypatch.setattr(_ScriptedPool, "widths", [])
    jobs = [Job(name, ("f.jpg",), (0.0, 0.0, 1.0, 1.0)) for name in "abcdef"]
    outcomes = list(runner._pooled_outcomes(jobs, TrackerSpec("opencv", "kcf"), tmp_path, 3, 1, False))
    assert sorted(o.name for o in outcomes) == list("abcdef")  # one outcome per job
    assert {o.name: o.status for o in outcomes} == dict(a="done", b="failed", c="done", d="done", e="failed", f="done")
    assert all("worker process died" in o.error for o in outcomes if o.status == "failed")
    # Three wide pools break ({a,b,c}, then {d,e,f}); the six suspects then run one per 1-wide pool until a
    # crash: a and b in the first, c, d and e in the second, f in the third.
    assert _ScriptedPool.widths == [3, 3, 1, 1, 1]
    assert caplog.text.count("each runs again alone") == 2


def test_run_benchmark_runs_one_shard_and_writes_its_record(tmp_path, bench):
    from bdtrack.evaluation import run_benchmark

    root, _ = bench
    out = tmp_path / "res"
    run = run_benchmark(
        uav123(root), TrackerSpec("opencv", "mosse"), out, dataset="uav123", root=root, shard_of=(2, 2), progress=False
    )
    (expected,) = (s.name for s in shard(uav123(root), 2, 2))
    assert [o.name for o in run.summary.done] == [expected] and sorted(p.name for p in out.glob("*.txt")) == [
        f"{expected}.txt",
        f"{expected}_fallback.txt",
        f"{expected}_time.txt",
    ]
    assert run.record_path == out / "eval_run_shard2of2.json"
    record = json.loads(run.record_path.read_text())
    assert record["shard"] == "2/2" and record["root"] == str(root) and record["split"] is None
    assert [s["name"] for s in record["sequences"]] == [expected]
    assert record["tracker_spec"]["kind"] == "opencv" and record["done"] == 1
    lines = run.lines()
    assert (
        lines[0]
        == f"opencv-mosse on uav123 shard 2/2: 1 sequences run, 0 skipped (already done), 0 failed; results in {out}"
    )
    assert lines[1].startswith("  20 frames, ") and lines[1].endswith(
        " frames kept the last box after an OpenCV failure"
    )


def test_a_dcf_run_with_other_options_is_refused(tmp_path, bench):
    from bdtrack.evaluation import run_benchmark
    from bdtrack.tracking.dcf import dcf_option_strings

    root, _ = bench
    out = tmp_path / "res"
    spec = TrackerSpec("dcf", "", track_overrides=dcf_option_strings({}), threads=1)
    assert len(run_benchmark(uav123(root), spec, out, dataset="uav123", progress=False).summary.done) == 2
    recorded = json.loads((out / "eval_setup.json").read_text())["tracker"]["track_overrides"]
    assert "redetect=true" in recorded and "anchor=0.6" in recorded  # every option, defaults included
    other = TrackerSpec("dcf", "", track_overrides=dcf_option_strings({"anchor": 0.2}), threads=1)
    with pytest.raises(ValueError, match=r"holds a run of another setup \(tracker.track_overrides"):
        run_benchmark(uav123(root), other, out, dataset="uav123", progress=False)


def test_a_results_folder_of_another_setup_is_refused_and_kept(tmp_path, bench):
    from bdtrack.evaluation import run_benchmark

    root, _ = bench
    out = tmp_path / "res"
    first = run_benchmark(uav123(root), TrackerSpec("opencv", "mosse"), out, dataset="uav123", progress=False)
    assert len(first.summary.done) == 2
    setup = json.loads((out / "eval_setup.json").read_text())
    assert setup["tracker"]["name"] == "mosse" and setup["dataset"] == "uav123" and setup["int_results"] is False
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # The same setup resumes (skips what is done); workers and threads are not part of the setup.
    again = run_benchmark(
        uav123(root), TrackerSpec("opencv", "mosse", threads=1), out, dataset="uav123", workers=2, progress=False
    )
    assert [o.status for o in again.summary.outcomes] == ["skipped", "skipped"]
    with pytest.raises(ValueError, match=r"holds a run of another setup \(tracker.name: 'mosse' -> 'kcf'; "):
        run_benchmark(uav123(root), TrackerSpec("opencv", "kcf"), out, dataset="uav123", progress=False)
    with pytest.raises(ValueError, match=r"int_results: False -> True"):
        run_benchmark(uav123(root), TrackerSpec("opencv", "mosse"), out, dataset="uav123", integer=True, progress=False)
    kept = {p.name: p.read_bytes() for p in out.iterdir() if p.name != "eval_run.json"}
    assert kept == {k: v for k, v in before.items() if k != "eval_run.json"}  # nothing written was lost
    # --overwrite reruns every sequence under the new setup, which becomes the folder's.
    third = run_benchmark(
        uav123(root), TrackerSpec("opencv", "kcf"), out, dataset="uav123", overwrite=True, progress=False
    )
    assert len(third.summary.done) == 2
    assert json.loads((out / "eval_setup.json").read_text())["tracker"]["name"] == "kcf"
    # A folder whose results are gone takes any setup (its eval_setup.json alone decides nothing).
    for p in out.glob("*.txt"):
        p.unlink()
    fourth = run_benchmark(uav123(root), TrackerSpec("opencv", "mosse"), out, dataset="uav123", progress=False)
    assert len(fourth.summary.done) == 2
    assert json.loads((out / "eval_setup.json").read_text())["tracker"]["name"] == "mosse"


def test_the_setup_names_the_weights_by_their_bytes(tmp_path):
    from bdtrack.evaluation.eval_run import run_setup

    weights = tmp_path / "w.safetensors"
    weights.write_bytes(b"abc")
    setup = run_setup(TrackerSpec(weights=str(weights)), "uav123", None, False)
    # SHA-256 of b"abc" (FIPS 180-2, appendix B.1).
    assert setup["tracker"]["weights_sha256"] == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
