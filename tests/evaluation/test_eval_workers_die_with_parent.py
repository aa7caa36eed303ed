"""``bdtrack eval --workers 2`` killed from outside (SIGKILL, or SIGTERM as ``timeout`` sends) leaves no worker.

Each test starts its own ``bdtrack eval`` process and signals only that pid; the workers it checks are
that process's own children, recognised by their start time so that a reused pid is not mistaken for one.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tests.evaluation.eval_layouts import write_jpg, write_rows

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads child processes from /proc")


def _stat(pid: int) -> tuple[int, str, int] | None:
    """(parent pid, state, start time) of a process, None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # after "pid (comm) "
    return int(fields[1]), fields[0], int(fields[19])


def _children(pid: int) -> dict[int, int]:
    """pid → start time of the live children of ``pid``."""
    found = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            stat = _stat(int(entry.name))
            if stat is not None and stat[0] == pid and stat[1] != "Z":
                found[int(entry.name)] = stat[2]
    return found


def _workers(pid: int) -> dict[int, int]:
    kids = _children(pid)
    out = {}
    for child, start in kids.items():
        try:
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmdline:
            out[child] = start
    return out


def _alive(processes: dict[int, int]) -> list[int]:
    """The processes of ``processes`` that still run (same pid and start time, not a zombie)."""
    alive = []
    for pid, start in processes.items():
        stat = _stat(pid)
        if stat is not None and stat[2] == start and stat[1] != "Z":
            alive.append(pid)
    return alive


def _long_folder_tree(root: Path, names=("clip_a", "clip_b"), frames: int = 6000) -> Path:
    """Two static clips long enough to keep two KCF workers busy for many seconds (frames are links)."""
    for k, name in enumerate(names):
        first = write_jpg(root / name / "000001.jpg", 160, 120, seed=k)
        for i in range(2, frames + 1):
            (root / name / f"{i:06d}.jpg").symlink_to(first.name)
        write_rows(root / name / "groundtruth.txt", [[40, 30, 40, 40]] * frames)
    return root


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_workers_end_when_eval_is_killed(tmp_path, sig):
    root = _long_folder_tree(tmp_path / "clips")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    argv = [sys.executable, "-m", "bdtrack.cli.main", "eval", "--dataset", "folder", "--root", str(root)]
    argv += ["--tracker", "opencv:kcf", "--workers", "2", "--threads", "1", "--out", str(tmp_path / "res")]
    proc = subprocess.Popen([*argv, "--no-progress"], env=env, stderr=subprocess.PIPE, text=True)
    workers: dict[int, int] = {}
    try:
        deadline = time.monotonic() + 60
        while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
            workers = _workers(proc.pid)
            time.sleep(0.05)
        assert len(workers) == 2, f"eval did not start two workers (rc {proc.poll()})"
        time.sleep(1.0)  # into their initializers or their first sequence
        assert len(_alive(workers)) == 2
        os.kill(proc.pid, sig)
        rc = proc.wait(timeout=30)
        deadline = time.monotonic() + 15
        while _alive(workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _alive(workers) == [], f"workers {_alive(workers)} outlived their parent (killed with {sig.name})"
        assert rc == (-signal.SIGKILL if sig == signal.SIGKILL else 128 + signal.SIGTERM)
        if sig == signal.SIGTERM:
            assert "stopped by SIGTERM" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
        for pid in _alive(workers):  # a failed run must not leave this test's own workers behind
            os.kill(pid, signal.SIGKILL)
