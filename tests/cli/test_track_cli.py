import json

import cv2
import numpy as np
import pytest
from tests.conftest import tiny_model_config

from bdtrack.cli.main import main
from bdtrack.models import build_model
from bdtrack.models.checkpoint import save_model


@pytest.fixture
def tiny_weights(tmp_path):
    return save_model(build_model(tiny_model_config()), tmp_path / "tiny.safetensors")


def _write_clip(path, n=8, size=(160, 120)):
    w, h = size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25, size)
    assert writer.isOpened()
    for i in range(n):
        f = np.full((h, w, 3), 90, np.uint8)
        cv2.rectangle(f, (30 + 3 * i, 40), (50 + 3 * i, 60), (0, 0, 255), -1)
        writer.write(f)
    writer.release()


def test_track_video_writes_one_box_per_frame(tmp_path, tiny_weights, capsys):
    clip = tmp_path / "clip.mp4"
    _write_clip(clip, n=8)
    boxes, video = tmp_path / "boxes.txt", tmp_path / "out.mp4"
    rc = main(
        [
            "track",
            str(clip),
            "--init",
            "30,40,20,20",
            "--weights",
            str(tiny_weights),
            "--device",
            "cpu",
            "--boxes",
            str(boxes),
            "--out",
            str(video),
            "--no-progress",
        ]
    )
    assert rc == 0
    rows = np.loadtxt(boxes, delimiter=",")
    assert rows.shape == (8, 4) and np.all(np.isfinite(rows))
    np.testing.assert_allclose(rows[0], [30, 40, 20, 20])
    cap = cv2.VideoCapture(str(video))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 8
    assert "tracked 8 frames" in capsys.readouterr().out


def test_track_folder_and_errors(tmp_path, tiny_weights, capsys):
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in (1, 2, 10):  # numeric order: 1, 2, 10
        cv2.imwrite(str(folder / f"{i}.jpg"), np.full((60, 80, 3), 10 * i, np.uint8))
    boxes = tmp_path / "b.txt"
    assert (
        main(
            [
                "track",
                str(folder),
                "--init",
                "10,10,20,20",
                "--weights",
                str(tiny_weights),
                "--boxes",
                str(boxes),
                "--no-progress",
            ]
        )
        == 0
    )
    assert np.loadtxt(boxes, delimiter=",").shape == (3, 4)

    (folder / "11.jpg").write_bytes(b"broken")
    assert main(["track", str(folder), "--init", "10,10,20,20", "--weights", str(tiny_weights), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "frame 11.jpg" in err and "cannot be decoded" in err

    not_video = tmp_path / "notes.mp4"
    not_video.write_text("hello")
    assert main(["track", str(not_video), "--init", "1,1,5,5", "--weights", str(tiny_weights)]) == 1
    assert "cannot be opened" in capsys.readouterr().err
    assert main(["track", str(folder), "--init", "1,1,0,5", "--weights", str(tiny_weights)]) == 1
    assert "--init box (1, 1, 0, 5) has zero width" in capsys.readouterr().err


def test_profile_json_reproduces_the_paper_ranges(capsys):
    assert main(["profile", "--json", "--no-latency"]) == 0
    out = json.loads(capsys.readouterr().out)
    # The paper's BDTrack-DeiT: params 5.8–7.9 M, FLOPs 1.7–2.4 G (thop convention), within ±0.15.
    assert abs(out["params_thop_min_M"] - 5.8) <= 0.15 and abs(out["params_thop_full_M"] - 7.9) <= 0.15
    assert abs(out["macs_thop_min_G"] - 1.7) <= 0.15 and abs(out["macs_thop_full_G"] - 2.4) <= 0.15
    assert abs(out["params_full_M"] - 7.9) <= 0.15 and abs(out["params_min_M"] - 5.8) <= 0.15
    # Exact counting adds the attention matmuls: 12 blocks × 2 × 320² × 192 MACs.
    assert out["macs_full_G"] - out["macs_thop_full_G"] == pytest.approx(12 * 2 * 320 * 320 * 192 / 1e9, abs=0.01)
    assert [d["blocks"] for d in out["depths"]] == [7, 8, 9, 10, 11, 12]
