"""Tiny dataset trees in the real layouts, written by the tests (frames are small JPEGs).

Every frame is a flat grey background with the target drawn as a solid colour rectangle at its box, so
a crop can be checked pixel by pixel. Boxes move one pixel per frame to the right and down.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

BACKGROUND = 60
TARGET_BGR = (40, 80, 220)


def box_at(i: int, x0: float = 30.0, y0: float = 20.0, w: float = 32.0, h: float = 24.0) -> np.ndarray:
    return np.array([x0 + i, y0 + 0.5 * i, w, h])


def draw_frame(path: Path, box: np.ndarray | None, size: tuple[int, int] = (160, 120)) -> None:
    w, h = size
    img = np.full((h, w, 3), BACKGROUND, np.uint8)
    if box is not None and np.all(np.isfinite(box)) and box[2] > 0 and box[3] > 0:
        x, y, bw, bh = (round(v) for v in box)
        img[max(y, 0) : y + bh, max(x, 0) : x + bw] = TARGET_BGR
    path.parent.mkdir(parents=True, exist_ok=True)
    ok = cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok, path


def write_boxes_txt(path: Path, boxes: np.ndarray, sep: str = ",") -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [sep.join("nan" if not np.isfinite(v) else f"{v:g}" for v in b) for b in boxes]
    path.write_text("\n".join(lines) + "\n")


def moving_boxes(n: int) -> np.ndarray:
    return np.stack([box_at(i) for i in range(n)])


def write_got10k(
    root: Path, num: int = 3, frames: int = 24, subset: str = "train", absent: dict[int, list[int]] | None = None
) -> list[str]:
    """``<root>/<subset>/GOT-10k_<Subset>_%06d`` sequences; ``absent[s]`` = frames of seq s marked absent."""
    absent = absent or {}
    prefix = "GOT-10k_Train" if subset == "train" else "GOT-10k_Val"
    names = [f"{prefix}_{k + 1:06d}" for k in range(num)]
    base = root / subset
    for s, name in enumerate(names):
        boxes = moving_boxes(frames)
        flags = np.zeros(frames, int)
        flags[absent.get(s, [])] = 1
        cover = np.where(flags == 1, 0, 8)
        for i in range(frames):
            draw_frame(base / name / f"{i + 1:08d}.jpg", None if flags[i] else boxes[i])
        write_boxes_txt(base / name / "groundtruth.txt", boxes)
        (base / name / "absence.label").write_text("\n".join(map(str, flags)) + "\n")
        (base / name / "cover.label").write_text("\n".join(map(str, cover)) + "\n")
        (base / name / "cut_by_image.label").write_text("\n".join("0" for _ in range(frames)) + "\n")
        (base / name / "meta_info.ini").write_text("[METAINFO]\nobject_class: car\nresolution: (160, 120)\n")
    (base / "list.txt").write_text("\n".join(names) + "\n")
    return names


def write_lasot(
    root: Path,
    classes: tuple[str, ...] = ("airplane", "bird"),
    per_class: int = 2,
    frames: int = 24,
    occluded: dict[str, list[int]] | None = None,
) -> list[str]:
    occluded = occluded or {}
    names = []
    for cls in classes:
        for n in range(1, per_class + 1):
            name = f"{cls}-{n}"
            names.append(name)
            seq = root / cls / name
            boxes = moving_boxes(frames)
            occ = np.zeros(frames, int)
            occ[occluded.get(name, [])] = 1
            for i in range(frames):
                draw_frame(seq / "img" / f"{i + 1:08d}.jpg", None if occ[i] else boxes[i])
            write_boxes_txt(seq / "groundtruth.txt", boxes)
            (seq / "full_occlusion.txt").write_text(",".join(map(str, occ)))
            (seq / "out_of_view.txt").write_text(",".join("0" for _ in range(frames)))
            (seq / "nlp.txt").write_text(f"the {cls}")
    return names


def write_trackingnet(
    root: Path,
    chunks: tuple[int, ...] = (0, 1),
    per_chunk: int = 2,
    frames: int = 24,
    zero_rows: dict[str, list[int]] | None = None,
) -> list[str]:
    zero_rows = zero_rows or {}
    names = []
    for k in chunks:
        for v in range(per_chunk):
            vid = f"vid{k}_{v}"
            names.append(vid)
            boxes = moving_boxes(frames)
            boxes[zero_rows.get(vid, []), 2:] = 0
            for i in range(frames):
                draw_frame(root / f"TRAIN_{k}" / "frames" / vid / f"{i}.jpg", boxes[i])
            write_boxes_txt(root / f"TRAIN_{k}" / "anno" / f"{vid}.txt", boxes)
    return names


def write_coco(root: Path, split: str = "train2017", layout: str = "images") -> dict:
    """Two images; annotations: 2 normal, 1 crowd, 1 sub-pixel. Returns the json written."""
    folder = root / "images" / split if layout == "images" else root / split
    boxes = {1: [box_at(0), box_at(20, x0=10, y0=30)], 2: [box_at(5)]}
    images, anns = [], []
    for image_id, bs in boxes.items():
        name = f"{image_id:012d}.jpg"
        images.append({"id": image_id, "file_name": name, "width": 160, "height": 120})
        img_path = folder / name
        draw_frame(img_path, bs[0])
        for b in bs:
            anns.append(
                {
                    "id": 100 + len(anns),
                    "image_id": image_id,
                    "bbox": [float(v) for v in b],
                    "iscrowd": 0,
                    "category_id": 1,
                    "area": float(b[2] * b[3]),
                }
            )
    anns.append({"id": 200, "image_id": 1, "bbox": [5.0, 5.0, 20.0, 20.0], "iscrowd": 1, "category_id": 1})
    anns.append({"id": 201, "image_id": 2, "bbox": [5.0, 5.0, 0.5, 12.0], "iscrowd": 0, "category_id": 1})
    data = {"images": images, "annotations": anns, "categories": [{"id": 1, "name": "thing"}]}
    (root / "annotations").mkdir(parents=True, exist_ok=True)
    (root / "annotations" / f"instances_{split}.json").write_text(json.dumps(data))
    return data


def write_folder(
    root: Path,
    names: tuple[str, ...] = ("clip_a", "clip_b"),
    frames: int = 24,
    img_dir: bool = True,
    nan_rows: dict[str, list[int]] | None = None,
) -> list[str]:
    """Frames named ``frame1.jpg`` … ``frame24.jpg`` (natural order differs from lexical order)."""
    nan_rows = nan_rows or {}
    for name in names:
        boxes = moving_boxes(frames)
        boxes[nan_rows.get(name, [])] = np.nan
        folder = root / name / "img" if img_dir else root / name
        for i in range(frames):
            draw_frame(folder / f"frame{i + 1}.jpg", boxes[i])
        write_boxes_txt(root / name / "groundtruth.txt", boxes, sep="\t")
    return list(names)
