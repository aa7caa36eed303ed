"""Result overlays: plot colours on the boxes, the ground truth drawn last, contact sheets, the CLI."""

from __future__ import annotations

import numpy as np
import pytest

from bdtrack.cli.main import main
from bdtrack.evaluation.overlay import bgr_colors, contact_sheet, draw_frame

cv2 = pytest.importorskip("cv2")


def test_colours_are_the_plot_colours():
    colors = bgr_colors(["a", "b"])
    assert colors["a"] == (180, 119, 31)  # matplotlib C0 #1f77b4 as BGR
    assert colors["b"] == (14, 127, 255)  # C1 #ff7f0e


def test_ground_truth_is_drawn_last_and_visible():
    frame = np.zeros((100, 200, 3), np.uint8)
    same = np.array([[50.0, 40.0, 60.0, 30.0]])
    canvas = draw_frame(frame, 0, {"a": same}, same, bgr_colors(["a"]), legend=False)
    # The tracker's box and the ground truth coincide: the top edge shows the ground truth's white line.
    assert tuple(canvas[40, 80]) == (255, 255, 255)
    other = np.array([[10.0, 60.0, 20.0, 20.0]])
    canvas = draw_frame(frame, 0, {"a": other}, same, bgr_colors(["a"]), legend=False)
    assert tuple(canvas[60, 15]) == bgr_colors(["a"])["a"]
    assert not frame.any()  # the input frame is left as it was


def test_absent_target_is_said(tmp_path):
    frame = np.zeros((60, 200, 3), np.uint8)
    gt = np.array([[np.nan] * 4])
    canvas = draw_frame(frame, 0, {}, gt, {}, legend=False)
    assert canvas[40:, :120].any()  # "target absent" written at the bottom left


def test_contact_sheet_grid(tmp_path):
    frames = [np.full((90, 160, 3), i, np.uint8) for i in range(25)]
    boxes = {"a": np.tile([10.0, 10.0, 20.0, 20.0], (25, 1))}
    path = contact_sheet(frames, boxes, None, tmp_path / "s.png", every=5, columns=4, tile_width=160)
    sheet = cv2.imread(str(path))
    assert sheet.shape == (2 * 90, 4 * 160, 3)  # 5 tiles (0, 5, 10, 15, 20) in rows of 4


def test_show_cli_writes_a_sheet(tmp_path):
    root = tmp_path / "folder"
    seq = root / "s1"
    seq.mkdir(parents=True)
    for i in range(3):
        cv2.imwrite(str(seq / f"{i + 1:04d}.jpg"), np.full((48, 64, 3), 90, np.uint8))
    (seq / "groundtruth.txt").write_text("5,5,10,10\n6,6,10,10\n7,7,10,10\n")
    res = tmp_path / "results" / "mine"
    res.mkdir(parents=True)
    (res / "s1.txt").write_text("5,5,10,10\n6,6,10,10\n8,8,10,10\n")
    out = tmp_path / "sheet.png"
    rc = main(
        ["show", "--dataset", "folder", "--root", str(root), "--sequence", "s1"]
        + ["--results", str(res), "--out", str(out), "--every", "1"]
    )
    assert rc == 0 and cv2.imread(str(out)) is not None
    assert (
        main(
            [
                "show",
                "--dataset",
                "folder",
                "--root",
                str(root),
                "--sequence",
                "nope",
                "--results",
                str(res),
                "--out",
                str(out),
            ]
        )
        == 1
    )
