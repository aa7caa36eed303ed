"""Still pairs from photographs: random part-of-scene targets written as a COCO tree the coco adapter reads."""

from __future__ import annotations

import json

import cv2
import numpy as np

from bdtrack.cli.main import main
from bdtrack.data.datasets import coco
from bdtrack.data.stills import StillsSettings, write_stills


def test_boxes_lie_inside_their_photos_and_follow_the_seed(tmp_path):
    rng = np.random.default_rng(0)
    photos = [("a", rng.integers(0, 255, (120, 200, 3), np.uint8)), ("b", rng.integers(0, 255, (90, 60, 3), np.uint8))]
    settings = StillsSettings(boxes_per_image=25)
    assert write_stills(tmp_path / "x", photos, settings, seed=3) == {"images": 2, "annotations": 50, "seed": 3}
    meta = json.loads((tmp_path / "x/annotations/instances_train2017.json").read_text())
    sizes = {img["id"]: (img["width"], img["height"]) for img in meta["images"]}
    for ann in meta["annotations"]:
        x, y, w, h = ann["bbox"]
        width, height = sizes[ann["image_id"]]
        assert w > 0 and h > 0 and x >= 0 and y >= 0 and x + w <= width + 0.05 and y + h <= height + 0.05
        assert 0.002 * 0.9 <= w * h / (width * height) <= 0.12 * 1.1  # the area range, up to rounding
    write_stills(tmp_path / "y", photos, settings, seed=3)
    again = json.loads((tmp_path / "y/annotations/instances_train2017.json").read_text())
    assert again["annotations"] == meta["annotations"]
    table = coco.load_table(tmp_path / "x", "train2017")  # the training adapter reads the tree as it is
    assert len(table) == 50


def test_cli_reads_a_folder_and_refuses_nothing_to_read(tmp_path, capsys):
    (tmp_path / "photos").mkdir()
    cv2.imwrite(str(tmp_path / "photos" / "p.png"), np.full((64, 80, 3), 120, np.uint8))
    assert main(["data", "stills", "--out", str(tmp_path / "out"), "--photos", str(tmp_path / "photos")]) == 0
    assert "1 photos, 40 targets (seed 0)" in capsys.readouterr().out
    assert main(["data", "stills", "--out", str(tmp_path / "out2")]) == 2
