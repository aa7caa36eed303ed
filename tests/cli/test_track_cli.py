import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from tests.conftest import tiny_model_config

from bdtrack.cli.main import main
from bdtrack.models import build_model
from bdtrack.models.checkpoint import save_model
from bdtrack.utils.threads import default_threads, resolve_threads

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def tiny_weights(tmp_path):
    return save_model(build_model(tiny_model_config()), tmp_path / "tiny.safetensors")


def _write_clip(path, n=8, size=(160, 120)):
    w, h = size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25, size)
    assert writer.isOpened()
    for i in range(n):
        f = np.full((h, w, 3), 90, np.uint8)
        cv2.rectangle(f, (30 + 3 * i, 40), (50 + 3 * i, 60), (0, 0, 255), -1)
        writer.write(f)
    writer.release()


def test_track_video_writes_one_box_per_frame(tmp_path, tiny_weights, capsys):
    clip = tmp_path / "clip.mp4"
    _write_clip(clip, n=8)
    boxes, video = tmp_path / "boxes.txt", tmp_path / "out.mp4"
    rc = main(
        [
            "track",
            str(clip),
            "--init",
            "30,40,20,20",
            "--weights",
            str(tiny_weights),
            "--device",
            "cpu",
            "--precision",
            "fp32",  # the reference tracker below runs fp32; auto would pick bf16 on a CPU with bf16 units
            "--boxes",
            str(boxes),
            "--out",
            str(video),
            "--no-progress",
        ]
    )
    assert rc == 0
    rows = np.loadtxt(boxes, delimiter=",", usecols=range(4))
    assert rows.shape == (8, 4) and np.all(np.isfinite(rows))
    np.testing.assert_allclose(rows[0], [30, 40, 20, 20])
    # Beside each box the frame's score and the tracker's state: those of the same tracker run here.
    lines = [line.split(",") for line in boxes.read_text().splitlines()]
    assert lines[0][4:] == ["1.0000", "init"] and all(len(f) == 6 for f in lines)
    from bdtrack.tracking import Tracker
    from bdtrack.tracking.video import FrameSource

    frames = [frame for _, frame in FrameSource(str(clip))]
    tracker = Tracker.from_weights(tiny_weights, device="cpu")
    tracker.initialize(frames[0], (30, 40, 20, 20))
    results = [tracker.track(f) for f in frames[1:]]
    np.testing.assert_allclose([float(f[4]) for f in lines[1:]], [r.score for r in results], atol=6e-5)
    assert [f[5] for f in lines[1:]] == [r.state for r in results]
    # Such a file starts another track (--init @FILE takes its first box).
    again = tmp_path / "again.txt"
    argv = ["track", str(clip), "--init", f"@{boxes}", "--weights", str(tiny_weights), "--device", "cpu"]
    assert main([*argv, "--boxes", str(again), "--no-progress", "--max-frames", "2"]) == 0
    assert again.read_text().splitlines()[0] == "30,40,20,20,1.0000,init"
    cap = cv2.VideoCapture(str(video))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 8
    assert "tracked 8 frames" in capsys.readouterr().out


def test_track_folder_and_errors(tmp_path, tiny_weights, capsys):
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in (1, 2, 10):  # numeric order: 1, 2, 10
        cv2.imwrite(str(folder / f"{i}.jpg"), np.full((60, 80, 3), 10 * i, np.uint8))
    boxes = tmp_path / "b.txt"
    assert (
        main(
            [
                "track",
                str(folder),
                "--init",
                "10,10,20,20",
                "--weights",
                str(tiny_weights),
                "--boxes",
                str(boxes),
                "--no-progress",
            ]
        )
        == 0
    )
    assert np.loadtxt(boxes, delimiter=",", usecols=range(4)).shape == (3, 4)

    (folder / "11.jpg").write_bytes(b"broken")
    cmd = ["track", str(folder), "--init", "10,10,20,20", "--weights", str(tiny_weights), "--no-progress"]
    assert main([*cmd, "--boxes", str(boxes)]) == 1
    err = capsys.readouterr().err
    assert "frame 11.jpg" in err and "cannot be decoded" in err
    assert np.loadtxt(boxes, delimiter=",", usecols=range(4)).shape == (3, 4)  # the earlier boxes kept

    not_video = tmp_path / "notes.mp4"
    not_video.write_text("hello")
    assert main(["track", str(not_video), "--init", "1,1,5,5", "--weights", str(tiny_weights)]) == 1
    assert "cannot be opened" in capsys.readouterr().err
    with pytest.raises(SystemExit) as usage:
        main(["track", str(folder), "--init", "1,1,0,5", "--weights", str(tiny_weights)])
    assert usage.value.code == 2 and "argument --init: box (1, 1, 0, 5) has zero width" in capsys.readouterr().err


def test_profile_json_reproduces_the_paper_ranges(capsys):
    assert main(["profile", "--json", "--no-latency"]) == 0
    out = json.loads(capsys.readouterr().out)
    # The paper's BDTrack-DeiT: params 5.8–7.9 M, FLOPs 1.7–2.4 G (thop convention), within ±0.15.
    assert abs(out["params_thop_min_M"] - 5.8) <= 0.15 and abs(out["params_thop_full_M"] - 7.9) <= 0.15
    assert abs(out["macs_thop_min_G"] - 1.7) <= 0.15 and abs(out["macs_thop_full_G"] - 2.4) <= 0.15
    assert abs(out["params_full_M"] - 7.9) <= 0.15 and abs(out["params_min_M"] - 5.8) <= 0.15
    # Exact counting adds the attention matmuls: 12 blocks × 2 × 320² × 192 MACs.
    assert out["macs_full_G"] - out["macs_thop_full_G"] == pytest.approx(12 * 2 * 320 * 320 * 192 / 1e9, abs=0.01)
    assert [d["blocks"] for d in out["depths"]] == [7, 8, 9, 10, 11, 12]


def _frame_folder(folder, n, size=(96, 64)):
    folder.mkdir()
    w, h = size
    for i in range(n):
        f = np.full((h, w, 3), 90, np.uint8)
        x = 20 + (i % 40)
        cv2.rectangle(f, (x, 20), (x + 16, 36), (0, 0, 255), -1)
        cv2.imwrite(str(folder / f"{i:05d}.jpg"), f)
    return folder


def _rows_so_far(path):
    """The box file as a reader finds it mid-run: whole lines of 4 finite numbers, a score and a state only."""
    text = path.read_text() if path.exists() else ""
    assert text == "" or text.endswith("\n"), f"partial line at the end of {text[-60:]!r}"
    rows = [line.split(",") for line in text.splitlines()]
    assert all(len(r) == 6 and all(np.isfinite(float(v)) for v in r[:5]) for r in rows)
    assert all(r[5] in ("init", "tracked", "uncertain", "lost") for r in rows)
    return len(rows)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_track_writes_boxes_as_it_goes_and_stops_cleanly_on_a_signal(tmp_path, tiny_weights, sig):
    frames = _frame_folder(tmp_path / "frames", 3000)
    boxes, video = tmp_path / "boxes.txt", tmp_path / "out.mp4"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO / "src")}
    cmd = [sys.executable, "-m", "bdtrack", "track", str(frames), "--init", "20,20,16,16", "--weights"]
    cmd += [str(tiny_weights), "--threads", "1", "--boxes", str(boxes), "--out", str(video), "--no-progress"]
    proc = subprocess.Popen(cmd, env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        seen = [0]
        while seen[-1] < 20 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
            seen.append(_rows_so_far(boxes))
        assert seen[-1] >= 20 and proc.poll() is None, proc.stderr.read() if proc.poll() is not None else seen
        assert seen == sorted(seen)  # rows only ever added, each read whole
        proc.send_signal(sig)  # the process this test started, by its pid
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 128 + sig, err
    stopped = re.search(rf"stopped by {sig.name} after (\d+) frames", out)
    assert stopped, out
    n = int(stopped.group(1))
    assert 20 <= n < 3000
    rows = np.loadtxt(boxes, delimiter=",", usecols=range(4))
    assert rows.shape == (n, 4)
    np.testing.assert_allclose(rows[0], [20, 20, 16, 16])
    cap = cv2.VideoCapture(str(video))  # closed properly: readable, every written frame in it
    assert cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == n
    cap.release()


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--init", "1,2,3,4", "--max-frames", "-3"], "argument --max-frames: '-3' is negative"),
        (["--init", "1,,2,3,4"], "argument --init: '1,,2,3,4' is not four numbers x,y,w,h"),
        (["--init", "1,2,3,4,"], "argument --init: '1,2,3,4,' is not four numbers x,y,w,h"),
        (["--init", "1,2,3,4", "--boxes", "{tmp}"], "argument --boxes: '{tmp}' is a folder; give a file name"),
        (["--init", "1,2,3,4", "--out", "{tmp}/"], "argument --out: '{tmp}/' is a folder; give a file name"),
        (["--init", "1,2,3,4", "--threads", "0"], "argument --threads: '0' is not a number of threads >= 1"),
        (["--init", "1,2,3,4", "--exit-policy", "fixed:0"], "argument --exit-policy: 'fixed:0' is not one of"),
        (["--init", "1,2,3,4", "--tracker", "opencv:foo"], "argument --tracker: 'opencv:foo' is not bdtrack, corr"),
        (["--init", "@{tmp}/none.txt"], "argument --init: annotation file '{tmp}/none.txt' does not exist"),
    ],
)
def test_track_refuses_bad_arguments_before_any_work(tmp_path, capsys, extra, message):
    # The source and the weights do not exist: any work would fail on them first, with status 1.
    argv = ["track", str(tmp_path / "missing.mp4"), "--weights", str(tmp_path / "missing.safetensors")]
    with pytest.raises(SystemExit) as usage:
        main(argv + [a.format(tmp=tmp_path) for a in extra])
    assert usage.value.code == 2
    assert message.format(tmp=tmp_path) in capsys.readouterr().err


def test_track_refuses_network_options_for_an_opencv_tracker(tmp_path, capsys):
    argv = ["track", str(tmp_path / "missing.mp4"), "--init", "1,2,3,4", "--tracker", "opencv:kcf"]
    assert main([*argv, "--weights", "w.safetensors", "--backend", "openvino"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: bdtrack track")
    assert "bdtrack track: error: --weights w.safetensors, --backend openvino given, but --tracker opencv:kcf" in err


def test_track_init_from_a_box_file(tmp_path, tiny_weights, capsys):
    clip = tmp_path / "clip.mp4"
    _write_clip(clip, n=3)
    gt = tmp_path / "groundtruth_rect.txt"
    gt.write_text("30,40,20,20\n33,40,20,20\n36,40,20,20\n")  # a benchmark's ground truth: its first box
    boxes = tmp_path / "boxes.txt"
    argv = ["track", str(clip), "--init", f"@{gt}", "--weights", str(tiny_weights), "--threads", "1"]
    assert main([*argv, "--boxes", str(boxes), "--no-progress"]) == 0
    np.testing.assert_allclose(np.loadtxt(boxes, delimiter=",", usecols=range(4))[0], [30, 40, 20, 20])
    gt.write_text("\n")
    with pytest.raises(SystemExit) as usage:
        main(argv)
    assert usage.value.code == 2 and f"the file {str(gt)!r} holds no box" in capsys.readouterr().err


def test_track_threads_sets_every_library(tmp_path, tiny_weights, capsys):
    clip = tmp_path / "clip.mp4"
    _write_clip(clip, n=3)
    before = torch.get_num_threads(), cv2.getNumThreads()
    try:
        argv = ["track", str(clip), "--init", "30,40,20,20", "--weights", str(tiny_weights), "--no-progress"]
        assert main([*argv, "--threads", "1"]) == 0
        assert (torch.get_num_threads(), cv2.getNumThreads()) == (1, 1)
        assert "(track() only; threads: 1)" in capsys.readouterr().out
        assert main(argv) == 0  # default: auto
        assert torch.get_num_threads() == default_threads()
    finally:
        torch.set_num_threads(before[0])
        cv2.setNumThreads(before[1])


@pytest.mark.parametrize("cores, workers, auto, every", [(1, 1, 1, 1), (2, 1, 1, 2), (16, 1, 4, 16), (16, 4, 2, 4)])
def test_thread_defaults_leave_half_the_cores(monkeypatch, cores, workers, auto, every):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(cores)))
    assert resolve_threads("auto", workers) == default_threads(workers) == auto
    assert resolve_threads("all", workers) == every
    assert resolve_threads(3, workers) == 3


@pytest.mark.parametrize("tracker", ["opencv:csrt", "correlation", "dcf"])
def test_track_with_a_tracker_without_a_network(tmp_path, capsys, tracker):
    clip = tmp_path / "clip.mp4"
    _write_clip(clip, n=8)  # a red square moving 3 px per frame
    boxes = tmp_path / "boxes.txt"
    argv = ["track", str(clip), "--init", "30,40,21,21", "--tracker", tracker, "--threads", "1"]
    assert main([*argv, "--boxes", str(boxes), "--no-progress"]) == 0
    rows = np.loadtxt(boxes, delimiter=",", usecols=range(4))
    assert rows.shape == (8, 4)
    assert abs(rows[-1, 0] - (30 + 3 * 7)) <= 3 and abs(rows[-1, 1] - 40) <= 3  # followed it
    out = capsys.readouterr().out
    assert "tracked 8 frames" in out and f"with {tracker}" in out and "mean blocks" not in out
    # An init box outside the frame is named with where it came from.
    assert main(["track", str(clip), "--init", "500,40,21,21", "--tracker", tracker, "--no-progress"]) == 1
    assert "--init box on frame" in capsys.readouterr().err


def test_a_track_box_file_that_is_not_one_names_the_line(tmp_path):
    from bdtrack.data.annotations import AnnotationError, read_track_output

    path = tmp_path / "boxes.txt"
    path.write_text("1,2,3,4,1.0000,init\n2,2,3,4,0.8125,tracked\n\n3,2,3,4,0.1,gone\n")
    with pytest.raises(AnnotationError, match=r"boxes.txt:4: '3,2,3,4,0.1,gone' is not x,y,w,h,score,state"):
        read_track_output(path)
    path.write_text("1,2,3,4,1.0000,init\n2,2,3,4,0.8125,tracked\n")
    boxes, scores, states = read_track_output(path)
    np.testing.assert_array_equal(boxes, [[1, 2, 3, 4], [2, 2, 3, 4]])
    assert scores.tolist() == [1.0, 0.8125] and states == ["init", "tracked"]
