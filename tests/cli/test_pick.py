"""``bdtrack pick``: the page on 127.0.0.1, its endpoints, and a real drag in a headless Chromium."""

from __future__ import annotations

import json
import os
import re
import select
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest
from tests.cli.browser import Chromium, chromium_path

from bdtrack.data.annotations import read_boxes

REPO = Path(__file__).resolve().parents[2]


def _frames(folder: Path, w: int, h: int) -> np.ndarray:
    folder.mkdir()
    first = np.zeros((h, w, 3), np.uint8)
    first[:, :, 1] = np.linspace(0, 255, w, dtype=np.uint8)[None, :]
    cv2.rectangle(first, (w // 4, h // 4), (w // 2, h // 2), (0, 0, 255), -1)
    cv2.imwrite(str(folder / "000001.png"), first)
    cv2.imwrite(str(folder / "000002.png"), np.zeros((h, w, 3), np.uint8))
    return first


def _start(source: Path, *extra: str) -> tuple[subprocess.Popen, str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO / "src")}
    cmd = [sys.executable, "-m", "bdtrack", "pick", str(source), *extra]
    proc = subprocess.Popen(cmd, env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 60)
    line = proc.stdout.readline() if ready else ""
    found = re.search(r"http://127\.0\.0\.1:\d+/", line)
    if not found:
        proc.kill()
        raise AssertionError(f"no URL from bdtrack pick: {line!r} {proc.stderr.read()[-2000:]}")
    return proc, found.group(0)


def _post(url: str, body: bytes) -> tuple[int, dict]:
    request = urllib.request.Request(url + "box", body, {"Content-Type": "application/json"}, method="POST")
    try:
        with urllib.request.urlopen(request, timeout=10) as answer:
            return answer.status, json.load(answer)
    except urllib.error.HTTPError as err:
        return err.code, json.load(err)


def _finish(proc: subprocess.Popen, timeout: float = 30) -> tuple[int | None, str, str]:
    """Its exit status and output; one still running after ``timeout`` (a failed test) is killed, by its
    handle, and gives None."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        return None, out, err
    return proc.returncode, out, err


def test_pick_serves_the_first_frame_and_takes_a_checked_box(tmp_path: Path) -> None:
    first = _frames(tmp_path / "clip", 320, 240)
    save = tmp_path / "init.txt"
    proc, url = _start(tmp_path / "clip", "--save", str(save), "--timeout", "60")
    try:
        assert url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(url, timeout=10) as page:
            html = page.read().decode()
        assert "320&times;240" in html and 'src="/frame.jpg"' in html
        with urllib.request.urlopen(url + "frame.jpg", timeout=10) as image:
            shown = cv2.imdecode(np.frombuffer(image.read(), np.uint8), cv2.IMREAD_COLOR)
        assert shown.shape == first.shape and np.abs(shown.astype(int) - first).mean() < 3  # JPEG of frame 1
        with pytest.raises(urllib.error.HTTPError) as missing:
            urllib.request.urlopen(url + "etc/passwd", timeout=10)
        assert missing.value.code == 404

        assert _post(url, b"not json") == (400, {"error": 'the body is not JSON {"box": [x, y, w, h]}'})
        status, answer = _post(url, json.dumps({"box": [10, 20, 0, 30]}).encode())
        assert status == 400 and answer["error"] == "picked box (10, 20, 0, 30) has zero width"
        status, answer = _post(url, json.dumps({"box": [400, 20, 10, 30]}).encode())
        assert status == 400 and "lies outside the 320x240 frame" in answer["error"]
        assert proc.poll() is None  # refused boxes do not end it

        status, answer = _post(url, json.dumps({"box": [80, 60, 81, 61]}).encode())
        assert status == 200 and answer["init"] == "80,60,81,61"
        assert answer["command"] == f"bdtrack track {tmp_path / 'clip'} --init @{save}"
    finally:
        rc, out, err = _finish(proc)
    assert rc == 0, err
    assert "--init 80,60,81,61\n" in out and f"bdtrack track {tmp_path / 'clip'} --init @{save}\n" in out
    np.testing.assert_array_equal(read_boxes(save), [[80, 60, 81, 61]])


def test_pick_stops_by_itself_when_no_box_comes(tmp_path: Path) -> None:
    _frames(tmp_path / "clip", 64, 48)
    proc, _ = _start(tmp_path / "clip", "--timeout", "1")
    rc, _, err = _finish(proc)
    assert rc == 1 and "no box was picked within --timeout 1 s" in err


@pytest.mark.skipif(chromium_path() is None, reason="no Chromium (apt-get install chromium); the HTTP test above runs")
def test_pick_by_dragging_in_a_headless_browser(tmp_path: Path) -> None:
    # A frame wider than the window: the page shows it scaled down and must map the drag back to pixels.
    _frames(tmp_path / "clip", 1280, 720)
    proc, url = _start(tmp_path / "clip", "--timeout", "90")
    browser = Chromium(chromium_path(), tmp_path / "profile", size=(800, 600))
    try:
        browser.open(url)
        browser.wait_for("document.getElementById('frame').complete && document.getElementById('frame').naturalWidth")
        rect = browser.evaluate("JSON.stringify(document.getElementById('frame').getBoundingClientRect())")
        rect = json.loads(rect)
        scale = 1280 / rect["width"]
        assert scale > 1.2  # really scaled
        start = (rect["left"] + 320 / scale, rect["top"] + 180 / scale)
        end = (rect["left"] + 640 / scale, rect["top"] + 360 / scale)
        browser.drag(start, end)
        shown = browser.evaluate("document.getElementById('value').textContent")
        x, y, w, h = (int(v) for v in shown.removeprefix("--init ").split(","))
        assert abs(x - 320) <= 2 and abs(y - 180) <= 2 and abs(w - 320) <= 3 and abs(h - 180) <= 3
        button = json.loads(browser.evaluate("JSON.stringify(document.getElementById('use').getBoundingClientRect())"))
        browser.click(button["left"] + button["width"] / 2, button["top"] + button["height"] / 2)
        result = browser.wait_for(
            "document.getElementById('result').textContent.includes('bdtrack track') && "
            "document.getElementById('result').textContent"
        )
        assert f"--init {x},{y},{w},{h}" in result
    finally:
        browser.close()
        rc, out, err = _finish(proc)
    assert rc == 0, err
    assert f"--init {x},{y},{w},{h}\n" in out and f"bdtrack track {tmp_path / 'clip'} --init {x},{y},{w},{h}" in out
