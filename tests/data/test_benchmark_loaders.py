"""Benchmark loaders on small fake trees in each real layout, and the official tables they carry."""

from __future__ import annotations

import numpy as np
import pytest
from tests.evaluation.eval_layouts import boxes, write_jpg, write_rows

from bdtrack.data.annotations import AnnotationError
from bdtrack.data.benchmarks import BENCHMARKS
from bdtrack.data.benchmarks.uav123 import UAV20L_LENGTHS, official_lengths, sequence_table
from bdtrack.data.registry import CheckReport, DatasetLayoutError

NAN = np.nan


def load(name, root, split=None):
    spec = BENCHMARKS[name]
    return {s.name: s for s in spec.load(root, split if split is not None else spec.splits[0])}


def check(name, root, seqs):
    spec = BENCHMARKS[name]
    report = CheckReport(name, str(root))
    spec.check(root, spec.splits[0], list(seqs.values()), report)
    return report


# ---------------------------------------------------------------------------------------------- tables


def test_uav123_tables_have_the_official_totals():
    lengths = official_lengths()
    assert len(lengths) == 123 and sum(lengths.values()) == 112578
    assert len(UAV20L_LENGTHS) == 20 and sum(UAV20L_LENGTHS.values()) == 58670
    table = sequence_table()
    assert table["bird1_2"] == ("bird1", 775, 1477)
    assert table["uav1_3"] == ("uav1", 2473, 3469)
    assert table["car1_1"][2] == table["car1_2"][1] == 751  # shared boundary frame
    ten = sequence_table(fps10=True)
    # Spot values of AVTrack's uav123_10fps loader.
    assert ten["bird1_2"] == ("bird1", 259, 493) and ten["uav1_3"] == ("uav1", 825, 1157)
    assert ten["bike1"] == ("bike1", 1, 1029) and ten["car1_s"] == ("car1_s", 1, 492)
    assert ten["group3_4"] == ("group3", 1457, 1843)


def test_other_official_tables():
    from bdtrack.data.benchmarks.dtb70 import DTB70_LENGTHS
    from bdtrack.data.benchmarks.otb import official_lengths as otb_lengths
    from bdtrack.data.benchmarks.uavdt import UAVDT_LENGTHS
    from bdtrack.data.datasets.lasot import test_list

    assert len(UAVDT_LENGTHS) == 50 and sum(UAVDT_LENGTHS.values()) == 37084
    assert len(DTB70_LENGTHS) == 70 and sum(DTB70_LENGTHS.values()) == 15777
    names = test_list()
    assert len(names) == 280 == len(set(names)) and "airplane-1" in names
    otb = otb_lengths()
    assert len(otb) == 100 and otb["BlurCar1"] == 742 and otb["Tiger1"] == 349 and otb["Diving"] == 215


# ---------------------------------------------------------------------------------------------- UAV123


def _uav123_frames(root, subset, folder, first, count):
    for i in range(first, first + count):
        write_jpg(root / "data_seq" / subset / folder / f"{i:06d}.jpg", seed=i)


def test_uav123_split_sequences_start_at_their_official_frame(tmp_path):
    gt = boxes(4)
    gt[2] = NAN
    write_rows(tmp_path / "anno/UAV123/bird1_2.txt", gt)
    write_rows(tmp_path / "anno/UAV123/uav2.txt", boxes(3))
    (tmp_path / "anno/UAV123/att").mkdir()
    (tmp_path / "anno/UAV123/att/bird1_2.txt").write_text("1,0,1,1,0,0,1,0,0,0,1,0\n")
    _uav123_frames(tmp_path, "UAV123", "bird1", 775, 4)
    _uav123_frames(tmp_path, "UAV123", "uav2", 1, 3)
    seqs = load("uav123", tmp_path)
    assert list(seqs) == ["bird1_2", "uav2"]
    bird = seqs["bird1_2"]
    assert [p.name for p in bird.frames] == ["000775.jpg", "000776.jpg", "000777.jpg", "000778.jpg"]
    assert bird.frames[0].parent.name == "bird1" and all(p.is_file() for p in bird.frames)
    assert bird.invalid_rows == 1 and np.isnan(bird.boxes[2]).all()
    assert (
        bird.attributes["SV"] and bird.attributes["OV"] and not bird.attributes["FOC"] and "MB" not in bird.attributes
    )
    report = check("uav123", tmp_path, seqs)
    assert any("bird1_2 has 4 frames, official 703" in p for p in report.problems)
    assert any("121 of the 123 official UAV123 sequences are missing" in p for p in report.problems)


def test_uav123_layout_with_custom_names_and_motion_blur_column(tmp_path):
    write_rows(tmp_path / "anno/UAV123/synth_7.txt", boxes(5))
    (tmp_path / "anno/UAV123/att").mkdir()
    (tmp_path / "anno/UAV123/att/synth_7.txt").write_text("0,0,0,1,0,0,0,0,0,0,1,0,1\n")
    _uav123_frames(tmp_path, "UAV123", "synth_7", 1, 5)
    seqs = load("uav123", tmp_path)
    s = seqs["synth_7"]
    assert s.frames[0].name == "000001.jpg" and s.frames[0].parent.name == "synth_7" and len(s) == 5
    assert s.attributes["MB"] and s.attributes["FM"] and s.attributes["CM"] and not s.attributes["SV"]
    report = check("uav123", tmp_path, seqs)
    assert report.ok and any("custom tree" in n for n in report.notes) and any("MB" in n for n in report.notes)


def test_uav123_attribute_file_with_wrong_column_count_is_an_error(tmp_path):
    write_rows(tmp_path / "anno/UAV123/a.txt", boxes(2))
    (tmp_path / "anno/UAV123/att").mkdir()
    (tmp_path / "anno/UAV123/att/a.txt").write_text("1,0,1\n")
    with pytest.raises(AnnotationError, match="has 3 columns; expected 12 or 13"):
        load("uav123", tmp_path)


def test_uav123_10fps_and_uav20l(tmp_path):
    write_rows(tmp_path / "anno/UAV123_10fps/bird1_2.txt", boxes(3))
    _uav123_frames(tmp_path, "UAV123_10fps", "bird1", 259, 3)
    s = load("uav123_10fps", tmp_path)["bird1_2"]
    assert s.frames[0].name == "000259.jpg" and "UAV123_10fps" in s.frames[0].parts
    write_rows(tmp_path / "anno/UAV20L/bird1.txt", boxes(3))
    _uav123_frames(tmp_path, "UAV123", "bird1", 1, 3)
    s = load("uav20l", tmp_path)["bird1"]
    assert [p.name for p in s.frames] == ["000001.jpg", "000002.jpg", "000003.jpg"] and all(
        p.is_file() for p in s.frames
    )


# ---------------------------------------------------------------------------------------------- UAVDT


@pytest.mark.parametrize("official", [False, True])
def test_uavdt_both_layouts(tmp_path, official):
    anno = tmp_path / ("UAV-benchmark-SOT_v1.0/anno" if official else "anno")
    images = tmp_path / ("UAV-benchmark-S" if official else "sequences")
    write_rows(anno / "S0101_gt.txt", boxes(3))
    (anno / "att").mkdir(parents=True)
    (anno / "att/S0101_att.txt").write_text("1,0,0,1,0,1,0,0,1\n")
    for i in (1, 2, 10):  # numeric order, not string order
        write_jpg(images / "S0101" / f"img{i:06d}.jpg")
    s = load("uavdt", tmp_path)["S0101"]
    assert [p.name for p in s.frames] == ["img000001.jpg", "img000002.jpg", "img000010.jpg"]
    assert s.attributes == {
        "BC": True,
        "CM": False,
        "OM": False,
        "SO": True,
        "IV": False,
        "OB": True,
        "SV": False,
        "LT": False,
        "LO": True,
    }
    report = check("uavdt", tmp_path, {"S0101": s})
    assert any("S0101 has 3 frames, official 1784" in p for p in report.problems)


def test_uavdt_wrong_layout_names_both(tmp_path):
    with pytest.raises(DatasetLayoutError, match="anno/ \\+ sequences/"):
        load("uavdt", tmp_path)


# ---------------------------------------------------------------------------------------------- VisDrone


def test_visdrone_split_folder_seven_digit_frames_attributes_and_initialization(tmp_path):
    base = tmp_path / "VisDrone2019-SOT-test-dev"
    write_rows(base / "annotations/uav0000001_00000_s.txt", boxes(3))
    (base / "attributes").mkdir()
    (base / "attributes/uav0000001_00000_s_attr.txt").write_text("0,1,0,0,0,0,0,0,0,0,0,1\n")
    for i in range(1, 4):
        write_jpg(base / "sequences/uav0000001_00000_s" / f"img{i:07d}.jpg")
    write_rows(base / "initialization/uav0000002_00000_s.txt", boxes(1))
    for i in range(1, 5):
        write_jpg(base / "sequences/uav0000002_00000_s" / f"img{i:07d}.jpg")
    seqs = load("visdrone2018", tmp_path)  # "test" finds the -test-dev folder
    a, b = seqs["uav0000001_00000_s"], seqs["uav0000002_00000_s"]
    assert a.frames[0].name == "img0000001.jpg" and a.attributes["BC"] and a.attributes["VC"] and not a.attributes["SV"]
    assert len(b.boxes) == 4 and np.isnan(b.boxes[1:]).all() and b.invalid_rows == 3
    assert list(load("visdrone2019", base)) == list(seqs)  # root = the split folder itself


# ---------------------------------------------------------------------------------------------- DTB70


def test_dtb70_zero_rows_are_kept_and_counted(tmp_path):
    gt = boxes(5)
    gt[2:4] = 0
    write_rows(tmp_path / "Car6/groundtruth_rect.txt", gt)
    for i in range(1, 6):
        write_jpg(tmp_path / "Car6/img" / f"{i:05d}.jpg")
    write_rows(tmp_path / "att/Car6.txt", [[1, 0, 1, 0, 1, 0, 0, 1, 0, 0, 1]])
    s = load("dtb70", tmp_path)["Car6"]
    assert s.invalid_rows == 2 and (s.boxes[2] == 0).all() and not s.visible[2]
    assert s.attributes["MB"] and s.attributes["OV"] and not s.attributes["DEF"]
    report = check("dtb70", tmp_path, {"Car6": s})
    assert any("Car6 has 5 frames, official 381" in p for p in report.problems)


# ---------------------------------------------------------------------------------------------- UAVTrack112


def test_uavtrack112_names_with_spaces_mixed_separators_and_long_term_subset(tmp_path):
    name = "air conditioning box1"
    (tmp_path / "anno").mkdir()
    (tmp_path / "anno" / f"{name}.txt").write_text("1,2,10,8\n2 3 10 8\n3\t4\t10\t8\n")
    write_rows(tmp_path / "anno/dark car1-n.txt", boxes(2))
    write_rows(tmp_path / "anno_l" / f"{name}.txt", boxes(3, x0=50))
    (tmp_path / "att").mkdir()
    (tmp_path / "att" / f"{name}.txt").write_text("1 0 1 0 0 0 0 0 0 0 1 0 0\n")
    for seq, n in ((name, 3), ("dark car1-n", 2)):
        for i in range(1, n + 1):
            write_jpg(tmp_path / "data_seq" / seq / f"{i:05d}.jpg")
    seqs = load("uavtrack112", tmp_path)
    s = seqs[name]
    assert s.boxes[1].tolist() == [2, 3, 10, 8] and s.boxes[2].tolist() == [3, 4, 10, 8]
    assert s.attributes["FM"] and s.attributes["LT"] and s.attributes["LI"] and not s.attributes["SO"]
    long_term = load("uavtrack112_l", tmp_path)
    assert list(long_term) == [name] and long_term[name].boxes[0, 0] == 50
    assert not check("uavtrack112_l", tmp_path, long_term).ok  # 1 of 45


# ---------------------------------------------------------------------------------------------- OTB


def test_otb_special_cases(tmp_path):
    write_rows(tmp_path / "BlurCar1/groundtruth_rect.txt", boxes(3), sep="\t")
    for i in range(245, 251):
        write_jpg(tmp_path / "BlurCar1/img" / f"{i:04d}.jpg")
    write_rows(tmp_path / "Jogging/groundtruth_rect.1.txt", boxes(2))
    write_rows(tmp_path / "Jogging/groundtruth_rect.2.txt", boxes(2, x0=40))
    write_rows(tmp_path / "Tiger1/groundtruth_rect.txt", boxes(8))
    write_rows(tmp_path / "Board/groundtruth_rect.txt", boxes(2))
    for seq, digits in (("Jogging", 4), ("Tiger1", 4), ("Board", 5)):
        for i in range(1, 11):
            write_jpg(tmp_path / seq / "img" / f"{i:0{digits}d}.jpg")
    seqs = load("otb100", tmp_path)
    assert sorted(seqs) == ["BlurCar1", "Board", "Jogging_1", "Jogging_2", "Tiger1"]
    assert [p.name for p in seqs["BlurCar1"].frames] == ["0247.jpg", "0248.jpg", "0249.jpg"]
    assert seqs["Jogging_2"].boxes[0, 0] == 40 and seqs["Jogging_1"].frames == seqs["Jogging_2"].frames
    tiger = seqs["Tiger1"]  # initOmit 5: frames 6..8 with rows 6..8
    assert [p.name for p in tiger.frames] == ["0006.jpg", "0007.jpg", "0008.jpg"] and tiger.boxes[0, 0] == 4 + 5
    assert [p.name for p in seqs["Board"].frames] == ["00001.jpg", "00002.jpg"]  # extra images dropped


# ---------------------------------------------------------------------------------------------- LaSOT, GOT-10k


def test_lasot_test_visibility_and_own_list(tmp_path):
    seq = tmp_path / "airplane" / "airplane-1"
    write_rows(seq / "groundtruth.txt", boxes(4))
    (seq / "full_occlusion.txt").write_text("0,0,1,0\n")
    (seq / "out_of_view.txt").write_text("0,0,0,1\n")
    for i in range(1, 5):
        write_jpg(seq / "img" / f"{i:08d}.jpg")
    # The rule of both LaSOT views: a listed sequence that is missing stops the load (training's rule;
    # the benchmark loader used to skip the 279 missing ones and score the one that is there).
    missing = r"lasot_test: 279 of the 280 LaSOT 'test' sequences are missing under .*\(airplane-9, airplane-13,"
    with pytest.raises(DatasetLayoutError, match=missing):
        load("lasot_test", tmp_path)
    (tmp_path / "testing_set.txt").write_text("airplane-1\n")
    s = load("lasot_test", tmp_path)["airplane-1"]
    assert s.visible.tolist() == [True, True, False, False] and s.frames[0].name == "00000001.jpg"
    assert all(p.is_file() for p in s.frames) and s.dataset == "lasot_test"
    assert check("lasot_test", tmp_path, {"airplane-1": s}).ok
    (tmp_path / "testing_set.txt").unlink()
    report = check("lasot_test", tmp_path, {"airplane-1": s})
    assert any("280 sequences officially; this tree has 1" in p for p in report.problems)
    # A listed sequence without its class level is found as well; so is a list file given as the split.
    (tmp_path / "airplane").rename(tmp_path / "flat")
    (tmp_path / "flat" / "airplane-1").rename(tmp_path / "airplane-1")
    (tmp_path / "names.txt").write_text("airplane-1\n")
    assert load("lasot_test", tmp_path, str(tmp_path / "names.txt"))["airplane-1"].visible.sum() == 2


def test_got10k_val_and_test(tmp_path):
    val = tmp_path / "val"
    write_rows(val / "GOT-10k_Val_000001/groundtruth.txt", boxes(3))
    (val / "GOT-10k_Val_000001/absence.label").write_text("0\n1\n0\n")
    (val / "list.txt").write_text("GOT-10k_Val_000001\n")
    test = tmp_path / "test"
    write_rows(test / "GOT-10k_Test_000001/groundtruth.txt", boxes(1))
    (test / "list.txt").write_text("GOT-10k_Test_000001\n")
    for folder in (val / "GOT-10k_Val_000001", test / "GOT-10k_Test_000001"):
        for i in range(1, 4):
            write_jpg(folder / f"{i:08d}.jpg")
    v = load("got10k_val", tmp_path)["GOT-10k_Val_000001"]
    assert v.visible.tolist() == [True, False, True] and len(v) == 3
    t = load("got10k_test", tmp_path)["GOT-10k_Test_000001"]
    assert len(t.boxes) == 3 and np.isnan(t.boxes[1:]).all() and len(t) == 3
    assert list(load("got10k_val", val)) == ["GOT-10k_Val_000001"]  # root = split folder


def test_got10k_val_scores_neither_absent_nor_fully_covered_frames(tmp_path):
    """The rule of the training view and of the official toolkit: cover 0 is not scored either."""
    seq = tmp_path / "val" / "GOT-10k_Val_000001"
    write_rows(seq / "groundtruth.txt", boxes(4))
    (seq / "absence.label").write_text("0\n1\n0\n0\n")
    (seq / "cover.label").write_text("8\n0\n0\n5\n")
    (tmp_path / "val" / "list.txt").write_text("GOT-10k_Val_000001\n")
    for i in range(1, 5):
        write_jpg(seq / f"{i:08d}.jpg")
    v = load("got10k_val", tmp_path)["GOT-10k_Val_000001"]
    assert v.visible.tolist() == [True, False, False, True] and v.dataset == "got10k_val"
    (seq / "cover.label").write_text("8\n0\n0\n")
    with pytest.raises(DatasetLayoutError, match=r"cover.label has 3 values, expected 4 \(groundtruth.txt has 4"):
        load("got10k_val", tmp_path)


# ---------------------------------------------------------------------------------------------- folder


def test_folder_layout_img_subfolder_or_flat_and_attributes(tmp_path):
    write_rows(tmp_path / "clip one/groundtruth.txt", boxes(3))
    for i in range(1, 4):
        write_jpg(tmp_path / "clip one/img" / f"frame_{i}.png")
    write_rows(tmp_path / "clip2/groundtruth.txt", [[1, 2, 3, 4], [NAN] * 4])
    for i in (1, 2):
        write_jpg(tmp_path / "clip2" / f"{i}.jpg")
    (tmp_path / "clip2/attributes.txt").write_text("MB 1\nFM 0\n")
    seqs = load("folder", tmp_path)
    assert [p.name for p in seqs["clip one"].frames] == ["frame_1.png", "frame_2.png", "frame_3.png"]
    assert seqs["clip2"].invalid_rows == 1 and seqs["clip2"].attributes == {"MB": True, "FM": False}


@pytest.mark.parametrize("name", sorted(n for n, spec in BENCHMARKS.items() if not spec.cache_root))
def test_every_benchmark_names_the_problem_on_an_empty_tree(tmp_path, name):
    with pytest.raises(DatasetLayoutError, match=name.split("_")[0]):
        BENCHMARKS[name].load(tmp_path, BENCHMARKS[name].splits[0])


def test_check_official_names_the_first_few_of_each_problem():
    from bdtrack.data.benchmarks.common import check_official
    from bdtrack.data.sequence import Sequence

    ones = np.ones((3, 4))
    seqs = [Sequence(f"s{i}", [], ones) for i in range(6)] + [Sequence(f"x{i}", [], ones) for i in range(10)]
    report = CheckReport("demo", ".")
    check_official(report, seqs, {f"s{i}": 4 for i in range(12)}, "DEMO")
    wrong = "; ".join(f"s{i} has 3 frames, official 4" for i in range(5))
    assert report.problems == [
        f"6 sequences differ from the official DEMO lengths: {wrong} ...",
        "6 of the 12 official DEMO sequences are missing: s6, s7, s8, s9, s10, s11",
    ]
    assert report.notes == [
        "10 sequences are not in the official DEMO list: " + ", ".join(f"x{i}" for i in range(8)) + " ..."
    ]
