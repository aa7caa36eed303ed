"""Training adapters on tiny trees in the real layouts: loading, visibility, splits and layout errors."""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from tests.data.fake_trees import (
    moving_boxes,
    write_coco,
    write_folder,
    write_got10k,
    write_lasot,
    write_trackingnet,
)

from bdtrack.cli import data_check
from bdtrack.data.benchmarks import BENCHMARKS
from bdtrack.data.catalog import all_datasets, train_spec
from bdtrack.data.datasets import TRAIN_DATASETS, coco, folder, got10k, lasot, trackingnet
from bdtrack.data.datasets.common import SPLITS_DIR, FramePattern
from bdtrack.data.datasets.source import SequenceSource, source_from_spec
from bdtrack.data.registry import CheckReport, DatasetLayoutError, resolve_root

# ---------------------------------------------------------------------------------------------- splits


def test_shipped_splits_have_their_published_sizes() -> None:
    vot = [int(v) for v in (SPLITS_DIR / "got10k_vottrain.txt").read_text().split()]
    val = [int(v) for v in (SPLITS_DIR / "got10k_votval.txt").read_text().split()]
    assert len(vot) == len(set(vot)) == 7086 and len(val) == len(set(val)) == 1249
    assert not set(vot) & set(val) and max(vot + val) < 9335
    assert 9335 - len(set(vot) | set(val)) == 1000  # the VOT-overlapping sequences
    train = (SPLITS_DIR / "lasot_train.txt").read_text().split()
    test = (SPLITS_DIR / "lasot_test.txt").read_text().split()
    assert len(train) == 1120 and len(test) == 280 and not set(train) & set(test)
    classes = {lasot.class_of(n) for n in train}
    assert len(classes) == 70
    assert all(sum(lasot.class_of(n) == c for n in test) == 4 for c in classes)


def test_registry_holds_the_adapters() -> None:
    assert set(TRAIN_DATASETS) == {"got10k", "lasot", "trackingnet", "coco", "folder"}
    assert {"got10k", "lasot", "trackingnet", "coco"} <= set(all_datasets())


def test_an_adapter_that_fails_to_import_is_not_hidden(monkeypatch: pytest.MonkeyPatch) -> None:
    """A broken benchmark package raises its ImportError, not "unknown dataset" with the name missing:
    the catalogue, which every look-up (get_dataset, train_spec, all_datasets) goes through, fails."""
    monkeypatch.setitem(sys.modules, "bdtrack.data.benchmarks", None)  # what a failed import leaves
    monkeypatch.delitem(sys.modules, "bdtrack.data.catalog")
    with pytest.raises(ImportError, match=r"bdtrack\.data\.benchmarks"):
        importlib.import_module("bdtrack.data.catalog")


# ---------------------------------------------------------------------------------------------- GOT-10k


def test_got10k_loads_frames_boxes_and_absence(tmp_path: Path) -> None:
    names = write_got10k(tmp_path, num=2, frames=24, absent={1: [3, 4]})
    seqs = got10k.load(tmp_path, "train")
    assert [s.name for s in seqs] == names
    assert len(seqs[0]) == 24 and seqs[0].frames[0].name == "00000001.jpg"
    assert seqs[0].frames[-1] == tmp_path / "train" / names[0] / "00000024.jpg"
    np.testing.assert_allclose(seqs[0].boxes, moving_boxes(24))
    assert seqs[0].visible.all()
    assert not seqs[1].visible[3] and not seqs[1].visible[4] and seqs[1].visible.sum() == 22
    assert seqs[0].frame(0).shape == (120, 160, 3)


def test_got10k_cover_zero_is_not_visible(tmp_path: Path) -> None:
    names = write_got10k(tmp_path, num=1)
    cover = tmp_path / "train" / names[0] / "cover.label"
    values = cover.read_text().split()
    values[7] = "0"
    cover.write_text("\n".join(values) + "\n")
    seq = got10k.load(tmp_path, "train")[0]
    assert not seq.visible[7] and seq.visible.sum() == 23


def test_got10k_index_split_file_and_vottrain_bounds(tmp_path: Path) -> None:
    names = write_got10k(tmp_path, num=3)
    split = tmp_path / "mine.txt"
    split.write_text("2\n0\n")
    assert [s.name for s in got10k.load(tmp_path, str(split))] == [names[2], names[0]]
    by_name = tmp_path / "names.txt"
    by_name.write_text(names[1] + "\n")
    assert [s.name for s in got10k.load(tmp_path, str(by_name))] == [names[1]]
    with pytest.raises(DatasetLayoutError, match=r"index 9331 but .*list.txt has only 3 lines"):
        got10k.load(tmp_path, "vottrain")


def test_got10k_val_subset(tmp_path: Path) -> None:
    write_got10k(tmp_path, num=2, subset="val")
    assert [s.name for s in got10k.load(tmp_path, "val")] == ["GOT-10k_Val_000001", "GOT-10k_Val_000002"]


def test_got10k_layout_errors_name_the_file(tmp_path: Path) -> None:
    names = write_got10k(tmp_path, num=1)
    seq_dir = tmp_path / "train" / names[0]
    with pytest.raises(DatasetLayoutError, match="unknown GOT-10k split 'test'"):
        got10k.load(tmp_path, "test")
    with pytest.raises(DatasetLayoutError, match="pass its parent"):
        got10k.load(tmp_path / "train", "train")
    gt = (seq_dir / "groundtruth.txt").read_text().splitlines()
    gt[4] = "1,2,three,4"
    (seq_dir / "groundtruth.txt").write_text("\n".join(gt) + "\n")
    with pytest.raises(DatasetLayoutError, match=r"groundtruth.txt:5: '1,2,three,4'"):
        got10k.load(tmp_path, "train")
    gt[4] = "1,2,3,4"
    (seq_dir / "groundtruth.txt").write_text("\n".join(gt) + "\n")
    (seq_dir / "absence.label").write_text("0\n" * 23)
    with pytest.raises(DatasetLayoutError, match=r"absence.label has 23 values, expected 24 \(groundtruth.txt"):
        got10k.load(tmp_path, "train")
    (seq_dir / "absence.label").write_text("0\n" * 24)
    (seq_dir / "00000024.jpg").unlink()
    with pytest.raises(DatasetLayoutError, match=r"frame 00000024.jpg \(number 24 of 24"):
        got10k.load(tmp_path, "train")


def test_got10k_check_hook_notes(tmp_path: Path) -> None:
    write_got10k(tmp_path, num=2, absent={0: [1, 2]})
    seqs = got10k.load(tmp_path, "train")
    report = CheckReport("got10k", str(tmp_path))
    got10k.check(tmp_path, "train", seqs, report)
    assert report.ok
    assert report.notes == [
        f"{tmp_path / 'train' / 'list.txt'} lists 2 sequences; the full GOT-10k train set has 9335",
        "2 frames are absent, fully covered or have no valid box (not sampled)",
    ]


def test_data_check_cli_names_a_missing_frame(tmp_path: Path) -> None:
    names = write_got10k(tmp_path, num=2)
    (tmp_path / "train" / names[1] / "00000010.jpg").unlink()
    report = data_check.check_tree("got10k", str(tmp_path), "train")
    assert not report.ok
    assert any(names[1] in p and "00000010.jpg" in p for p in report.problems)


# ---------------------------------------------------------------------------------------------- LaSOT


def test_lasot_loads_with_occlusion_flags(tmp_path: Path) -> None:
    write_lasot(tmp_path, occluded={"bird-2": [0, 1, 2]})
    names_file = tmp_path / "split.txt"
    names_file.write_text("bird-2\nairplane-1\n")
    seqs = lasot.load(tmp_path, str(names_file))
    assert [s.name for s in seqs] == ["bird-2", "airplane-1"]
    assert seqs[0].frames[0] == tmp_path / "bird" / "bird-2" / "img" / "00000001.jpg"
    assert seqs[0].visible.tolist()[:4] == [False, False, False, True] and seqs[1].visible.all()
    assert [s.name for s in lasot.load(tmp_path, "all")] == ["airplane-1", "airplane-2", "bird-1", "bird-2"]


def test_lasot_out_of_view_and_missing_sequences(tmp_path: Path) -> None:
    write_lasot(tmp_path, classes=("cat",), per_class=1)
    seq_dir = tmp_path / "cat" / "cat-1"
    flags = ["0"] * 24
    flags[5] = "1"
    (seq_dir / "out_of_view.txt").write_text(",".join(flags))
    assert lasot.load(tmp_path, "all")[0].visible.sum() == 23
    with pytest.raises(DatasetLayoutError, match=r"1120 of the 1120 LaSOT 'train' sequences are missing"):
        lasot.load(tmp_path, "train")
    (seq_dir / "full_occlusion.txt").write_text("0,0,x")
    with pytest.raises(DatasetLayoutError, match=r"full_occlusion.txt:1: 'x' is not an integer flag"):
        lasot.load(tmp_path, "all")


# ---------------------------------------------------------------------------------------------- TrackingNet


def test_trackingnet_chunks_zero_based_frames_and_invalid_rows(tmp_path: Path) -> None:
    write_trackingnet(tmp_path, chunks=(0, 2), zero_rows={"vid2_1": [0, 7]})
    seqs = trackingnet.load(tmp_path, "TRAIN_0,TRAIN_2")
    assert [s.name for s in seqs] == ["vid0_0", "vid0_1", "vid2_0", "vid2_1"]
    assert seqs[0].frames[0] == tmp_path / "TRAIN_0" / "frames" / "vid0_0" / "0.jpg"
    assert seqs[0].frames[23].name == "23.jpg"
    assert seqs[3].invalid_rows == 2 and not seqs[3].visible[7] and seqs[3].visible.sum() == 22
    with pytest.raises(DatasetLayoutError, match=r"TRAIN_1/anno' does not exist"):
        trackingnet.load(tmp_path, "TRAIN_0-2")


def test_trackingnet_split_parsing() -> None:
    assert trackingnet.parse_chunks("TRAIN_0-11") == list(range(12))
    assert trackingnet.parse_chunks("TRAIN_3,TRAIN_1-2") == [3, 1, 2]
    with pytest.raises(DatasetLayoutError, match="first-frame boxes"):
        trackingnet.parse_chunks("TEST")
    with pytest.raises(DatasetLayoutError, match=r"outside TRAIN_0..TRAIN_11"):
        trackingnet.parse_chunks("TRAIN_5-12")
    with pytest.raises(DatasetLayoutError, match=r"'train0' is not TRAIN_<k>"):
        trackingnet.parse_chunks("train0")


# ---------------------------------------------------------------------------------------------- COCO


@pytest.mark.parametrize("layout", ["images", "official"])
def test_coco_skips_crowd_and_tiny_boxes(tmp_path: Path, layout: str) -> None:
    data = write_coco(tmp_path, layout=layout)
    table = coco.load_table(tmp_path, "train2017")
    assert table.ann_ids.tolist() == [100, 101, 102]
    assert table.skipped_crowd == 1 and table.skipped_small == 1
    np.testing.assert_allclose(table.boxes[2], data["annotations"][2]["bbox"])
    seqs = coco.load(tmp_path, "train2017")
    assert len(seqs) == 3 and all(len(s) == 1 and s.visible[0] for s in seqs)
    assert seqs[0].frames[0] == seqs[1].frames[0] and seqs[0].frames[0].is_file()
    src = coco.source(tmp_path, "train2017")
    assert not src.is_video and len(src) == 3 and src.frame_path(2, 0).name == "000000000002.jpg"


def test_coco_json_errors(tmp_path: Path) -> None:
    write_coco(tmp_path)
    path = tmp_path / "annotations" / "instances_train2017.json"
    path.write_text('{"images": [], "annotations": [\n  {"id": 1,}\n]}')
    with pytest.raises(DatasetLayoutError, match=r"instances_train2017.json:2:\d+: not valid JSON"):
        coco.load_table(tmp_path, "train2017")
    path.write_text(json.dumps({"images": [], "annotations": [{"id": 5, "image_id": 9, "bbox": [1, 2, 3, 4]}]}))
    with pytest.raises(DatasetLayoutError, match="annotation 5 refers to image_id 9"):
        coco.load_table(tmp_path, "train2017")
    with pytest.raises(DatasetLayoutError, match="unknown COCO split 'train2019'"):
        coco.load_table(tmp_path, "train2019")


# ---------------------------------------------------------------------------------------------- folder


def test_folder_natural_order_nan_rows_and_absence(tmp_path: Path) -> None:
    write_folder(tmp_path, nan_rows={"clip_b": [2]})
    (tmp_path / "clip_a" / "absence.label").write_text("\n".join("1" if i == 9 else "0" for i in range(24)))
    seqs = folder.load(tmp_path, "")
    assert [s.name for s in seqs] == ["clip_a", "clip_b"]
    assert [p.name for p in seqs[0].frames[:3]] == ["frame1.jpg", "frame2.jpg", "frame3.jpg"]
    assert seqs[0].frames[9].name == "frame10.jpg"
    assert not seqs[0].visible[9] and seqs[0].visible.sum() == 23
    assert seqs[1].invalid_rows == 1 and not seqs[1].visible[2]


def test_folder_frames_beside_annotation_and_count_mismatch(tmp_path: Path) -> None:
    write_folder(tmp_path, names=("only",), img_dir=False)
    assert len(folder.load(tmp_path)[0]) == 24
    (tmp_path / "only" / "frame24.jpg").unlink()
    with pytest.raises(DatasetLayoutError, match=r"23 frames but 24 annotation rows.*rows in .*groundtruth"):
        folder.load(tmp_path)
    with pytest.raises(DatasetLayoutError, match=r"no <sequence>/groundtruth.txt under"):
        folder.load(tmp_path / "only")


def test_one_folder_adapter_serves_training_and_evaluation(tmp_path: Path) -> None:
    assert BENCHMARKS["folder"].load is folder.load_benchmark
    assert all_datasets()["folder"].load is folder.load_benchmark
    write_folder(tmp_path, names=("only",))
    seq_dir = tmp_path / "only"
    (seq_dir / "absence.label").write_text("\n".join("1" if i == 3 else "0" for i in range(24)))
    (seq_dir / "attributes.txt").write_text("MB 1\nFM 0\n")
    (seq_dir / "img" / "frame25.jpg").write_bytes((seq_dir / "img" / "frame24.jpg").read_bytes())
    (seq,) = folder.load_benchmark(tmp_path)
    assert len(seq) == 25 and seq.frames[-1].name == "frame25.jpg"  # kept, for data check and eval to report
    assert not seq.visible[3] and seq.visible.sum() == 23 and seq.attributes == {"MB": True, "FM": False}
    with pytest.raises(DatasetLayoutError, match=r"25 frames but 24 annotation rows"):
        folder.load(tmp_path)
    with pytest.raises(DatasetLayoutError, match=r"'bench' is not a list file"):
        folder.load_benchmark(tmp_path, "bench")


# ---------------------------------------------------------------------------------------------- sources


def test_sources_keep_only_sampleable_sequences(tmp_path: Path) -> None:
    write_got10k(tmp_path, num=3, absent={2: list(range(20))})  # 4 visible frames left
    src = source_from_spec(TRAIN_DATASETS["got10k"], tmp_path, "train")
    assert isinstance(src, SequenceSource) and len(src) == 2 and src.dropped == 1
    with pytest.raises(DatasetLayoutError, match="none of its 3 sequences has at least 30 frames"):
        source_from_spec(TRAIN_DATASETS["got10k"], tmp_path, "train", min_length=30)


def test_roots_from_bdtrack_data(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    write_got10k(tmp_path / "GOT-10k", num=1)
    monkeypatch.setenv("BDTRACK_DATA", str(tmp_path))
    assert resolve_root(TRAIN_DATASETS["got10k"], "") == tmp_path / "GOT-10k"
    monkeypatch.delenv("BDTRACK_DATA")
    with pytest.raises(DatasetLayoutError, match="set BDTRACK_DATA"):
        resolve_root(TRAIN_DATASETS["got10k"], "", where="data.datasets[0].root")


def test_unknown_dataset_and_benchmark_fallback() -> None:
    with pytest.raises(DatasetLayoutError, match="unknown training dataset 'imagenet'"):
        train_spec("imagenet")
    assert train_spec("uav123") is BENCHMARKS["uav123"]


def test_frame_pattern_behaves_as_a_list(tmp_path: Path) -> None:
    frames = FramePattern(tmp_path, "{:04d}.png", 5, start=0)
    assert len(frames) == 5 and frames[-1] == tmp_path / "0004.png"
    assert frames[1:3] == [tmp_path / "0001.png", tmp_path / "0002.png"]
    assert next(iter(frames)) == tmp_path / "0000.png"
    with pytest.raises(IndexError):
        frames[5]
