"""Picking the init box in a web browser: a small page served on 127.0.0.1 shows one frame and takes a box.

Needs no desktop OpenCV (the headless build has no ``selectROI``) and works over ``ssh -L``. The server
binds the loopback address only, answers three paths (``/`` the page, ``/frame.jpg`` the frame,
``POST /box`` the chosen box), and stops once a valid box is posted or the timeout passes.
"""

from __future__ import annotations

import http.server
import json
import logging
import threading
from collections.abc import Callable

import cv2
import numpy as np

from bdtrack.data.annotations import format_box
from bdtrack.tracking.frames import InvalidBoxError, check_box

log = logging.getLogger(__name__)

HOST = "127.0.0.1"

_PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>bdtrack pick: __TITLE__</title>
<style>
 body { font: 15px sans-serif; margin: 12px; }
 #stage { position: relative; display: inline-block; cursor: crosshair; user-select: none; touch-action: none; }
 #frame { display: block; max-width: calc(100vw - 24px); height: auto; }
 #box { position: absolute; border: 2px solid #00dc00; box-sizing: border-box; display: none; pointer-events: none; }
 #bar { margin: 8px 0; } #result { font-family: monospace; white-space: pre-wrap; }
</style></head>
<body>
<div id="bar">Drag a box around the target on the first frame of <b>__TITLE__</b> (__W__&times;__H__),
then <button id="use" disabled>use this box</button> <span id="value"></span></div>
<div id="stage"><img id="frame" src="/frame.jpg" alt="first frame" draggable="false"><div id="box"></div></div>
<p id="result"></p>
<script>
const img = document.getElementById("frame"), stage = document.getElementById("stage");
const boxEl = document.getElementById("box"), value = document.getElementById("value");
const use = document.getElementById("use"), result = document.getElementById("result");
let start = null, box = null;
function toImage(ev) {  // page position -> image pixels, inside the frame
  const r = img.getBoundingClientRect(), sx = img.naturalWidth / r.width, sy = img.naturalHeight / r.height;
  const x = Math.min(Math.max(ev.clientX - r.left, 0), r.width);
  const y = Math.min(Math.max(ev.clientY - r.top, 0), r.height);
  return {x: x * sx, y: y * sy};
}
function draw() {
  const r = img.getBoundingClientRect(), sx = img.naturalWidth / r.width, sy = img.naturalHeight / r.height;
  Object.assign(boxEl.style, {display: "block", left: box[0] / sx + "px", top: box[1] / sy + "px",
                              width: box[2] / sx + "px", height: box[3] / sy + "px"});
  value.textContent = "--init " + box.join(",");
  use.disabled = !(box[2] > 0 && box[3] > 0);
}
stage.addEventListener("pointerdown", ev => { start = toImage(ev); stage.setPointerCapture(ev.pointerId); });
stage.addEventListener("pointermove", ev => {
  if (!start) return;
  const p = toImage(ev), x0 = Math.round(Math.min(start.x, p.x)), y0 = Math.round(Math.min(start.y, p.y));
  box = [x0, y0, Math.round(Math.max(start.x, p.x)) - x0, Math.round(Math.max(start.y, p.y)) - y0];
  draw();
});
stage.addEventListener("pointerup", () => { start = null; });
use.addEventListener("click", async () => {
  const answer = await fetch("/box", {method: "POST", headers: {"Content-Type": "application/json"},
                                      body: JSON.stringify({box: box})});
  const data = await answer.json();
  result.textContent = answer.ok ? data.message + "\\n\\n" + data.command + "\\n\\nYou can close this page."
                                 : "refused: " + data.error;
  if (answer.ok) { use.disabled = true; document.title = "bdtrack pick: done"; }
});
</script></body></html>
"""


class BoxPicker:
    """Serves ``frame`` on ``http://127.0.0.1:PORT/`` until a box is posted (:meth:`wait`).

    Args:
        frame: The BGR uint8 frame to show.
        title: What the page calls the frame (the source's name).
        command: Turns the chosen box's ``x,y,w,h`` text into the command line the page shows.
        port: Port to listen on; 0 picks a free one (see :attr:`url`).
    """

    def __init__(self, frame: np.ndarray, title: str, command: Callable[[str], str], port: int = 0) -> None:
        ok, jpeg = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 92])
        if not ok:
            raise ValueError(f"the frame of {title} ({frame.shape}, {frame.dtype}) cannot be encoded as JPEG")
        self.hw = frame.shape[:2]
        self.box: np.ndarray | None = None
        self._done = threading.Event()
        self._lock = threading.Lock()
        page = (
            _PAGE.replace("__TITLE__", _html(title)).replace("__W__", str(self.hw[1])).replace("__H__", str(self.hw[0]))
        )
        self._files = {
            "/": ("text/html; charset=utf-8", page.encode("utf-8")),
            "/frame.jpg": ("image/jpeg", jpeg.tobytes()),
        }
        self._command = command
        self._server = http.server.ThreadingHTTPServer((HOST, port), self._handler_class())
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, name="bdtrack-pick", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}/"

    def wait(self, timeout: float | None = None) -> np.ndarray | None:
        """The posted box (x, y, w, h), or None when ``timeout`` seconds pass first."""
        self._done.wait(timeout)
        return self.box

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join()

    def __enter__(self) -> BoxPicker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def take(self, body: bytes) -> tuple[int, dict]:
        """Checks a posted ``{"box": [x, y, w, h]}`` against the frame; (HTTP status, JSON answer).
        The first valid box is kept: :meth:`wait` returns once its answer is sent."""
        if self.box is not None:
            return 409, {"error": "a box was taken already; this server is stopping"}
        try:
            box = json.loads(body.decode("utf-8"))["box"]
        except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError):
            return 400, {"error": 'the body is not JSON {"box": [x, y, w, h]}'}
        try:
            values = check_box(box, self.hw, "picked box")
        except InvalidBoxError as err:
            return 400, {"error": str(err)}
        self.box = values
        text = format_box(values)
        return 200, {"init": text, "message": f"--init {text}", "command": self._command(text)}

    def _handler_class(self) -> type[http.server.BaseHTTPRequestHandler]:
        picker = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                if self.path not in picker._files:
                    self._send(404, "text/plain", b"not found")
                    return
                self._send(200, *picker._files[self.path])

            def do_POST(self) -> None:
                if self.path != "/box":
                    self._send(404, "text/plain", b"not found")
                    return
                length = int(self.headers.get("Content-Length") or 0)
                with picker._lock:
                    status, answer = picker.take(self.rfile.read(min(length, 4096)))
                self._send(status, "application/json", json.dumps(answer).encode("utf-8"))
                if status == 200:
                    self.wfile.flush()
                    picker._done.set()  # after the answer is sent: the caller may exit at once

            def _send(self, status: int, kind: str, body: bytes) -> None:
                self.send_response(status)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, format: str, *args: object) -> None:
                log.debug("pick server: " + format, *args)

        return Handler


def _html(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")
