"""Results drawn onto their sequence: a video or a contact sheet, several trackers at once, with a legend.

Each tracker keeps the colour it has in the report's plots (:func:`bdtrack.evaluation.plots.tracker_colors`,
matplotlib's ``C0``…``C9``), so a box in the video and a curve in the plot match. The ground truth is
drawn last, white with a black outline, so no tracker's box hides it; frames where the target is absent
say so instead.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

from bdtrack.evaluation.plots import tracker_colors

GT_LABEL = "ground truth"
_WHITE = (255, 255, 255)
_BLACK = (0, 0, 0)


def bgr_colors(names: Sequence[str]) -> dict[str, tuple[int, int, int]]:
    """The plot colour of each tracker as an OpenCV BGR triple."""
    from matplotlib.colors import to_rgb

    out = {}
    for name, spec in tracker_colors(list(names)).items():
        r, g, b = (round(255 * c) for c in to_rgb(spec))
        out[name] = (b, g, r)
    return out


def _rect(frame: np.ndarray, box: np.ndarray, color: tuple[int, int, int], thickness: int) -> None:
    x, y, w, h = (round(float(v)) for v in box)
    cv2.rectangle(frame, (x, y), (x + w, y + h), color, thickness, cv2.LINE_8)


def draw_legend(frame: np.ndarray, entries: Sequence[tuple[str, tuple[int, int, int]]]) -> np.ndarray:
    """A legend box in the top-left corner: one coloured line and name per entry."""
    scale, pad, line_h = 0.45, 4, 16
    width = max(cv2.getTextSize(name, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0] for name, _ in entries) + 34
    height = line_h * len(entries) + 2 * pad
    overlay = frame[: min(height, frame.shape[0]), : min(width, frame.shape[1])]
    overlay[:] = (overlay * 0.35).astype(frame.dtype)
    for i, (name, color) in enumerate(entries):
        y = pad + line_h * i + line_h // 2
        cv2.line(frame, (pad, y), (pad + 20, y), color, 2, cv2.LINE_AA)
        cv2.putText(frame, name, (pad + 26, y + 4), cv2.FONT_HERSHEY_SIMPLEX, scale, _WHITE, 1, cv2.LINE_AA)
    return frame


def draw_frame(
    frame: np.ndarray,
    index: int,
    boxes: Mapping[str, np.ndarray],
    gt: np.ndarray | None,
    colors: Mapping[str, tuple[int, int, int]],
    legend: bool = True,
) -> np.ndarray:
    """One annotated copy of ``frame``: every tracker's box, the ground truth last, the legend, the index."""
    canvas = frame.copy()
    for name, pred in boxes.items():
        if index < len(pred) and np.all(np.isfinite(pred[index])):
            _rect(canvas, pred[index], colors[name], 2)
    if gt is not None and index < len(gt):
        if np.all(np.isfinite(gt[index])) and gt[index][2] > 0 and gt[index][3] > 0:
            _rect(canvas, gt[index], _BLACK, 3)
            _rect(canvas, gt[index], _WHITE, 1)
        else:
            cv2.putText(canvas, "target absent", (8, canvas.shape[0] - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.5, _WHITE, 1)
    if legend:
        entries = [(name, colors[name]) for name in boxes]
        if gt is not None:
            entries.append((GT_LABEL, _WHITE))
        draw_legend(canvas, entries)
    label = f"#{index}"
    (tw, _), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
    cv2.putText(canvas, label, (canvas.shape[1] - tw - 6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, _WHITE, 1, cv2.LINE_AA)
    return canvas


def write_video(
    frames: Sequence[np.ndarray] | Sequence[Path],
    boxes: Mapping[str, np.ndarray],
    gt: np.ndarray | None,
    path: str | Path,
    fps: float = 25.0,
) -> Path:
    """An MP4 of the sequence with every tracker's box, the ground truth and a legend."""
    from bdtrack.tracking.video import VideoWriter

    colors = bgr_colors(list(boxes))
    with VideoWriter(Path(path), fps) as writer:
        for i, frame in enumerate(frames):
            writer.write(draw_frame(_image(frame), i, boxes, gt, colors))
    return Path(path)


def contact_sheet(
    frames: Sequence[np.ndarray] | Sequence[Path],
    boxes: Mapping[str, np.ndarray],
    gt: np.ndarray | None,
    path: str | Path,
    every: int = 10,
    columns: int = 4,
    tile_width: int = 320,
) -> Path:
    """A PNG grid of every ``every``-th frame, each with the boxes, the ground truth and a legend."""
    colors = bgr_colors(list(boxes))
    tiles = []
    for i in range(0, len(frames), max(1, every)):
        canvas = draw_frame(_image(frames[i]), i, boxes, gt, colors, legend=not tiles)
        scale = tile_width / canvas.shape[1]
        tiles.append(cv2.resize(canvas, (tile_width, max(1, round(canvas.shape[0] * scale))), cv2.INTER_AREA))
    if not tiles:
        raise ValueError(f"no frames to draw into {path}")
    th = max(t.shape[0] for t in tiles)
    rows = []
    for r in range(0, len(tiles), columns):
        row = [np.pad(t, ((0, th - t.shape[0]), (0, 0), (0, 0))) for t in tiles[r : r + columns]]
        row += [np.zeros_like(row[0])] * (columns - len(row))
        rows.append(np.hstack(row))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), np.vstack(rows)):
        raise OSError(f"cannot write the contact sheet {path}")
    return path


def _image(frame: np.ndarray | Path | str) -> np.ndarray:
    if isinstance(frame, np.ndarray):
        return frame
    from bdtrack.data.sequence import read_frame

    return read_frame(frame)
