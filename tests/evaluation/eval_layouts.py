"""Tiny trees in the benchmarks' real layouts, written with cv2, for the evaluation tests.

``moving_square_benchmark`` writes the small UAV123-layout benchmark the runner and report tests (and
the demo numbers in the report) use: a textured square moving over a textured background.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def write_jpg(path: Path, w: int = 32, h: int = 24, seed: int = 0) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    assert cv2.imwrite(str(path), rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
    return path


def write_rows(path: Path, rows, sep: str = ",") -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [sep.join("NaN" if np.isnan(v) else f"{v:g}" for v in row) for row in np.asarray(rows, float)]
    path.write_text("\n".join(lines) + "\n")
    return path


def boxes(n: int, x0: float = 4, y0: float = 3) -> np.ndarray:
    return np.array([[x0 + i, y0 + i, 10, 8] for i in range(n)], dtype=float)


def moving_square_frames(
    n: int,
    size: tuple[int, int] = (160, 120),
    target: int = 40,
    seed: int = 0,
    velocity: tuple[float, float] = (2.0, 1.0),
) -> tuple[list[np.ndarray], np.ndarray]:
    """Frames (BGR) of a blurred-noise square moving over a blurred-noise background, and its boxes."""
    rng = np.random.default_rng(seed)
    w, h = size
    background = cv2.GaussianBlur(rng.integers(50, 150, (h, w, 3), dtype=np.uint8), (9, 9), 3)
    texture = cv2.GaussianBlur(rng.integers(0, 255, (target, target, 3), dtype=np.uint8), (5, 5), 1.5)
    frames, gt = [], []
    x, y = 10.0, 10.0
    vx, vy = velocity
    for _ in range(n):
        if not 0 <= x + vx <= w - target:
            vx = -vx
        if not 0 <= y + vy <= h - target:
            vy = -vy
        frame = background.copy()
        xi, yi = round(x), round(y)
        frame[yi : yi + target, xi : xi + target] = texture
        frames.append(frame)
        gt.append([xi, yi, target, target])
        x, y = x + vx, y + vy
    return frames, np.asarray(gt, dtype=float)


def moving_square_benchmark(
    root: Path,
    names: tuple[str, ...] = ("square_a", "square_b"),
    n: int = 20,
    size: tuple[int, int] = (160, 120),
    target: int = 40,
) -> dict[str, np.ndarray]:
    """A UAV123-layout benchmark (custom names, whole folders from frame 1, 13-column att files)."""
    root = Path(root)
    out = {}
    for k, name in enumerate(names):
        velocity = (2.0, 1.0) if k % 2 == 0 else (-3.0, 2.0)
        frames, gt = moving_square_frames(n, size, target, seed=k + 1, velocity=velocity)
        for i, frame in enumerate(frames, 1):
            path = root / "data_seq" / "UAV123" / name / f"{i:06d}.jpg"
            path.parent.mkdir(parents=True, exist_ok=True)
            assert cv2.imwrite(str(path), frame)
        write_rows(root / "anno" / "UAV123" / f"{name}.txt", gt)
        flags = [1, 0, 0, k % 2, 0, 0, 0, 0, 0, 0, 1, 0, 1 - k % 2]  # SV .. SOB, then MB
        (root / "anno" / "UAV123" / "att").mkdir(parents=True, exist_ok=True)
        (root / "anno" / "UAV123" / "att" / f"{name}.txt").write_text(",".join(map(str, flags)) + "\n")
        out[name] = gt
    return out
