"""A small dataset in GOT-10k layout, written by the tests that train on the real data pipeline.

Each sequence: a textured background and one coloured, patterned rectangle that drifts and changes size
slowly; ``groundtruth.txt`` holds its boxes, ``absence.label``/``cover.label`` mark it visible.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

COLOURS = ((40, 40, 220), (40, 200, 40), (220, 120, 30), (200, 40, 200), (30, 200, 220), (230, 230, 230))


def write_got10k_tree(
    root: Path, sequences: int = 3, frames: int = 20, size: tuple[int, int] = (160, 120), seed: int = 0
) -> Path:
    """Writes ``root/train/list.txt`` and ``root/train/GOT-10k_Train_00000i/``; returns ``root``."""
    rng = np.random.default_rng(seed)
    w_img, h_img = size
    train = root / "train"
    names = []
    for s in range(sequences):
        name = f"GOT-10k_Train_{s + 1:06d}"
        names.append(name)
        folder = train / name
        folder.mkdir(parents=True, exist_ok=True)
        noise = rng.integers(0, 255, size=(h_img // 4, w_img // 4, 3), dtype=np.uint8)
        background = cv2.resize(noise, (w_img, h_img), interpolation=cv2.INTER_LINEAR) // 3 + 60
        colour = np.array(COLOURS[s % len(COLOURS)], dtype=np.uint8)
        bw, bh = rng.uniform(22, 34), rng.uniform(18, 30)
        x, y = rng.uniform(20, w_img - 20 - bw), rng.uniform(20, h_img - 20 - bh)
        vx, vy = rng.uniform(-1.5, 1.5, size=2)
        boxes = []
        for f in range(frames):
            img = background.copy()
            scale = 1.0 + 0.1 * np.sin(f / 5 + s)
            w, h = bw * scale, bh * scale
            x = float(np.clip(x + vx, 2, w_img - w - 2))
            y = float(np.clip(y + vy, 2, h_img - h - 2))
            x0, y0, x1, y1 = round(x), round(y), round(x + w), round(y + h)
            img[y0:y1, x0:x1] = colour
            # A dark cross makes the object's centre visible at any scale.
            cx, cy = (x0 + x1) // 2, (y0 + y1) // 2
            img[cy - 1 : cy + 2, x0:x1] = colour // 3
            img[y0:y1, cx - 1 : cx + 2] = colour // 3
            cv2.imwrite(str(folder / f"{f + 1:08d}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
            boxes.append((x0, y0, x1 - x0, y1 - y0))
        (folder / "groundtruth.txt").write_text("".join(f"{a:.4f},{b:.4f},{c:.4f},{d:.4f}\n" for a, b, c, d in boxes))
        (folder / "absence.label").write_text("0\n" * frames)
        (folder / "cover.label").write_text("8\n" * frames)
    (train / "list.txt").write_text("".join(n + "\n" for n in names))
    return root
