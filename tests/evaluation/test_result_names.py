"""Result files come from sequence names: a name never writes outside ``--out``, two sequences never share one."""

from __future__ import annotations

import numpy as np
import pytest
from tests.evaluation.eval_layouts import boxes, write_jpg, write_rows

from bdtrack.cli.main import main
from bdtrack.data.datasets import folder
from bdtrack.evaluation import results as rf
from bdtrack.evaluation.report import ResultSet, score_results
from bdtrack.evaluation.runner import TrackerSpec, evaluate


def _clip(folder_path, n: int = 4, seed: int = 0) -> None:
    write_rows(folder_path / "groundtruth.txt", boxes(n))
    for i in range(1, n + 1):
        write_jpg(folder_path / f"{i:08d}.jpg", seed=seed + i)


def _files(root) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def test_a_list_entry_that_leaves_the_results_folder_is_refused(tmp_path, capsys):
    val = tmp_path / "GOT-10k" / "val"
    _clip(val / "GOT-10k_Val_000001")
    _clip(tmp_path / "escape" / "victim")  # what ../../escape/victim reaches from val/
    (val / "list.txt").write_text("GOT-10k_Val_000001\n../../escape/victim\n")
    before = _files(tmp_path)
    out = tmp_path / "results" / "kcf"  # out/../../escape/victim.txt would be tmp_path/escape/victim.txt
    argv = ["eval", "--dataset", "got10k_val", "--root", str(tmp_path / "GOT-10k"), "--tracker", "opencv:kcf"]
    assert main([*argv, "--out", str(out), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "sequence name '../../escape/victim' would put its result files outside" in err
    assert _files(tmp_path) == before  # nothing written, in --out or elsewhere


@pytest.mark.parametrize("name", ["../x", "a/../../x", "/tmp/x", "", "C:\\x"])
def test_names_that_leave_the_folder(tmp_path, name):
    with pytest.raises(ValueError, match="would put its result files outside"):
        rf.box_file(tmp_path, name)
    assert rf.box_file(tmp_path, "day/s1") == tmp_path / "day" / "s1.txt"


def test_same_base_names_in_a_folder_split_get_their_own_results(tmp_path):
    root = tmp_path / "clips"
    _clip(root / "day" / "s1", seed=0)
    _clip(root / "night" / "s1", n=5, seed=10)
    split = tmp_path / "split.txt"
    split.write_text("day/s1\nnight/s1\n")
    sequences = folder.load_benchmark(root, str(split))
    assert [s.name for s in sequences] == ["day/s1", "night/s1"]
    out = tmp_path / "res"
    summary = evaluate(sequences, TrackerSpec("opencv", "kcf"), out, progress=False)
    assert [o.status for o in summary.outcomes] == ["done", "done"]
    assert len(rf.read_result(out / "day" / "s1.txt")) == 4 and len(rf.read_result(out / "night" / "s1.txt")) == 5
    score = score_results(ResultSet("kcf", "folder", out), sequences)
    assert [s.name for s in score.sequences] == ["day/s1", "night/s1"]


def test_two_sequences_with_one_name_are_refused(tmp_path):
    sequences = folder.load_benchmark(_two_named_s1(tmp_path))
    twins = [sequences[0], type(sequences[0])("S1", sequences[1].frames, sequences[1].boxes)]
    with pytest.raises(ValueError, match=r"two sequences are named 's1' and 'S1': they would share one result file"):
        evaluate(twins, TrackerSpec("opencv", "kcf"), tmp_path / "res", progress=False)
    assert not (tmp_path / "res").exists()
    with pytest.raises(ValueError, match="two sequences are named"):
        score_results(ResultSet("kcf", "folder", tmp_path), twins)


def _two_named_s1(tmp_path):
    root = tmp_path / "clips"
    _clip(root / "s1")
    _clip(root / "s2")
    return root


def test_result_names_round_trip(tmp_path):
    rf.write_sequence(tmp_path, "day/s1", np.ones((2, 4)), [0.1, 0.2])
    assert rf.is_done(tmp_path, "day/s1") and rf.find_result(tmp_path, "day/s1") == tmp_path / "day" / "s1.txt"
