"""Still photographs with random part-of-scene targets, written as a COCO tree (one-frame videos).

Synthetic UAV scenes teach a tracker targets that are whole blobs on textured ground. Real targets are
often part of something larger (a face on a head, a bow tie on a suit, a car in a row of cars), and real
crops hold real textures. This module turns any photographs into still-image training pairs in the way
COCO is used for tracking (template and search crops of the same image, the search jittered): each target
is a random box of the photo, so the network has to find the template's own extent, not the blob it
belongs to. The boxes are drawn from a seed; the tree is written in COCO's layout
(``annotations/instances_train2017.json``, ``images/train2017/``) so the ``coco`` training adapter reads
it as it is.

Photos from the synthetic generator's test pool must not be used (they are the synthetic test split's
targets); :func:`package_train_photos` gives the package photos that are safe.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from bdtrack.utils.io import atomic_write_text

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".webp")
SPLIT = "train2017"


@dataclass(frozen=True)
class StillsSettings:
    """How targets are drawn from each photo.

    Attributes:
        boxes_per_image: Targets per photo.
        min_area / max_area: Box area as a fraction of the photo's area.
        max_aspect: Largest width/height ratio (and its inverse).
        max_side: Photos are downscaled so that their longer side is at most this (pixels).
    """

    boxes_per_image: int = 40
    min_area: float = 0.002
    max_area: float = 0.12
    max_aspect: float = 3.0
    max_side: int = 1280

    def __post_init__(self) -> None:
        if self.boxes_per_image < 1:
            raise ValueError(f"boxes_per_image={self.boxes_per_image} must be at least 1")
        if not 0 < self.min_area <= self.max_area < 1:
            raise ValueError(f"areas {self.min_area}..{self.max_area} must satisfy 0 < min <= max < 1")
        if self.max_aspect < 1:
            raise ValueError(f"max_aspect={self.max_aspect} must be at least 1")
        if self.max_side < 32:
            raise ValueError(f"max_side={self.max_side} must be at least 32")


def random_boxes(width: int, height: int, n: int, settings: StillsSettings, rng: np.random.Generator) -> np.ndarray:
    """``n`` (x, y, w, h) boxes inside a ``width``×``height`` image: log-uniform area, log-uniform aspect."""
    area = np.exp(rng.uniform(math.log(settings.min_area), math.log(settings.max_area), n)) * width * height
    aspect = np.exp(rng.uniform(-math.log(settings.max_aspect), math.log(settings.max_aspect), n))
    w = np.minimum(np.sqrt(area * aspect), width - 1.0)
    h = np.minimum(np.sqrt(area / aspect), height - 1.0)
    x = rng.uniform(0, 1, n) * (width - w)
    y = rng.uniform(0, 1, n) * (height - h)
    return np.round(np.stack([x, y, w, h], axis=1), 1)


def list_photos(folder: Path) -> list[Path]:
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"photo folder {str(folder)!r} does not exist")
    files = sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ValueError(f"photo folder {str(folder)!r} holds no {'/'.join(IMAGE_SUFFIXES)} image")
    return files


def package_train_photos() -> list[tuple[str, np.ndarray]]:
    """(name, BGR image) of the package photos in the synthetic generator's *train* pool (never test)."""
    from bdtrack.data.synth.sources import PACKAGE_SOURCES

    out = []
    for src in PACKAGE_SOURCES:
        if src.kind == "photo" and src.split == "train":
            image = src.load()
            if image.ndim == 2:
                image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
            out.append((src.name.replace(":", "_"), np.ascontiguousarray(image[:, :, :3])))
    return out


def write_stills(
    out: Path,
    photos: list[tuple[str, np.ndarray]],
    settings: StillsSettings,
    seed: int,
) -> dict:
    """Writes the COCO tree; returns a summary (images, annotations, seed)."""
    out = Path(out)
    image_dir = out / "images" / SPLIT
    image_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    images, annotations = [], []
    for i, (name, image) in enumerate(photos):
        h, w = image.shape[:2]
        scale = min(1.0, settings.max_side / max(h, w))
        if scale < 1.0:
            image = cv2.resize(image, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
            h, w = image.shape[:2]
        file_name = f"{i:06d}_{_safe(name)}.jpg"
        if not cv2.imwrite(str(image_dir / file_name), image, [cv2.IMWRITE_JPEG_QUALITY, 95]):
            raise OSError(f"cannot write {image_dir / file_name}")
        images.append({"id": i, "file_name": file_name, "width": w, "height": h, "source": name})
        for box in random_boxes(w, h, settings.boxes_per_image, settings, rng):
            annotations.append(
                {
                    "id": len(annotations),
                    "image_id": i,
                    "bbox": [float(v) for v in box],
                    "area": float(box[2] * box[3]),
                    "iscrowd": 0,
                    "category_id": 1,
                }
            )
    meta = {
        "info": {
            "description": "bdtrack stills: random part-of-scene targets in photographs",
            "seed": seed,
            "settings": settings.__dict__,
        },
        "images": images,
        "annotations": annotations,
        "categories": [{"id": 1, "name": "region"}],
    }
    (out / "annotations").mkdir(exist_ok=True)
    atomic_write_text(out / "annotations" / f"instances_{SPLIT}.json", json.dumps(meta))
    return {"images": len(images), "annotations": len(annotations), "seed": seed}


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)[:60]
