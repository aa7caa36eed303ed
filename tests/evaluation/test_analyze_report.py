"""Scoring result folders: layouts found, foreign formats read, tables in the paper's layout, speed numbers."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
from tests.evaluation.eval_layouts import moving_square_benchmark, write_jpg, write_rows

from bdtrack.cli import analyze
from bdtrack.cli.options import UsageError
from bdtrack.data.benchmarks import BENCHMARKS
from bdtrack.evaluation import report
from bdtrack.evaluation.metrics import score_sequence


def run_analyze(argv):
    parser = argparse.ArgumentParser()
    analyze.add_parser(parser.add_subparsers())
    args = parser.parse_args(["analyze", *argv])
    return args.func(args)


@pytest.fixture
def bench(tmp_path):
    root = tmp_path / "bench"
    return root, moving_square_benchmark(root, n=8)


def write_result(folder, name, boxes, sep=",", integer=False, times=None, prefix=""):
    folder.mkdir(parents=True, exist_ok=True)
    fmt = (lambda v: str(int(v))) if integer else (lambda v: f"{v:.3f}")
    (folder / f"{prefix}{name}.txt").write_text("\n".join(sep.join(fmt(v) for v in b) for b in boxes) + "\n")
    if times is not None:
        (folder / f"{prefix}{name}_time.txt").write_text("\n".join(f"{t:.6f}" for t in times) + "\n")


def test_discover_the_three_layouts(tmp_path, bench):
    _, gt = bench
    for name, boxes in gt.items():
        write_result(tmp_path / "one" / "uav123", name, boxes)  # one tracker's folder
        write_result(tmp_path / "many" / "trackA" / "uav123", name, boxes)  # several trackers
        write_result(tmp_path / "many" / "avtrack" / "deit_tiny" / "uav123", name, boxes)  # pytracking layout
        write_result(tmp_path / "flat" / "mytracker", name, boxes)  # flat
    found = report.discover([tmp_path / "one", tmp_path / "many", tmp_path / "flat" / "mytracker"], ["uav123"])
    assert [(r.tracker, r.folder.relative_to(tmp_path).as_posix()) for r in found] == [
        ("one", "one/uav123"),
        ("trackA", "many/trackA/uav123"),
        ("avtrack/deit_tiny", "many/avtrack/deit_tiny/uav123"),
        ("mytracker", "flat/mytracker"),
    ]


def test_foreign_results_tab_int_with_uav_prefix_score_like_floats(tmp_path, bench):
    root, gt = bench
    seqs = BENCHMARKS["uav123"].load(root, "UAV123")
    rng = np.random.default_rng(0)
    noisy = {n: np.floor(b + rng.normal(0, 3, b.shape).clip(-5, 5)) for n, b in gt.items()}
    for name, boxes in noisy.items():
        write_result(tmp_path / "ostrack" / "uav123", name, boxes, sep="\t", integer=True, prefix="uav_")
        write_result(tmp_path / "ours" / "uav123", name, boxes)
    a, b = (
        report.score_results(r, seqs) for r in report.discover([tmp_path / "ostrack", tmp_path / "ours"], ["uav123"])
    )
    assert a.summary.auc == b.summary.auc and a.summary.precision_20 == b.summary.precision_20
    expected = np.mean([score_sequence(noisy[s.name], s.boxes).auc for s in seqs])
    assert a.summary.auc == pytest.approx(expected)


def test_missing_sequences_are_an_error_unless_allowed(tmp_path, bench):
    root, gt = bench
    write_result(tmp_path / "r" / "uav123", "square_a", gt["square_a"])
    seqs = BENCHMARKS["uav123"].load(root, "UAV123")
    (found,) = report.discover([tmp_path / "r"], ["uav123"])
    with pytest.raises(FileNotFoundError, match=r"1 of 2 sequences have no result .*square_b"):
        report.score_results(found, seqs)
    partial = report.score_results(found, seqs, allow_missing=True)
    assert partial.summary.sequences == 1 and partial.missing == ["square_b"]


def test_speed_both_definitions(tmp_path, bench):
    root, gt = bench
    write_result(tmp_path / "r" / "uav123", "square_a", gt["square_a"], times=[0.5] + [0.1] * 7)
    write_result(tmp_path / "r" / "uav123", "square_b", gt["square_b"], times=[0.2] * 8)
    (found,) = report.discover([tmp_path / "r"], ["uav123"])
    s = report.score_results(found, BENCHMARKS["uav123"].load(root, "UAV123"))
    assert s.speed.frames == 16 and s.speed.fps == pytest.approx(16 / (0.5 + 0.7 + 1.6))
    assert s.speed.fps_mean_inv == pytest.approx(np.mean([(2 + 7 * 10) / 8, 5.0]))


def test_paper_table_with_two_datasets_and_average(tmp_path, bench, capsys):
    root, gt = bench
    folder_root = tmp_path / "clips"
    for name, boxes in gt.items():
        write_rows(folder_root / name / "groundtruth.txt", boxes)
        for i in range(1, len(boxes) + 1):
            src = root / "data_seq/UAV123" / name / f"{i:06d}.jpg"
            (folder_root / name / "img").mkdir(parents=True, exist_ok=True)
            (folder_root / name / "img" / src.name).write_bytes(src.read_bytes())
    for tracker, shift in (("good", 0.0), ("poor", 15.0)):
        for name, boxes in gt.items():
            pred = boxes + [shift, shift, 0, 0]
            write_result(tmp_path / "res" / tracker / "uav123", name, pred, times=[0.01] * len(pred))
            write_result(tmp_path / "res" / tracker / "folder", name, pred)
    out = tmp_path / "out"
    rc = run_analyze(
        [
            str(tmp_path / "res"),
            "--dataset",
            "uav123",
            "--root",
            str(root),
            "--dataset",
            "folder",
            "--root",
            str(folder_root),
            "--out",
            str(out),
            "--convention",
            "pysot",
            "--no-plots",
        ]
    )
    assert rc == 0
    printed = capsys.readouterr().out
    assert "Convention: pysot" in printed
    table = (out / "table.md").read_text()
    assert "| Tracker | UAV123 Prec. | UAV123 Succ. | Custom Prec. | Custom Succ. | Avg. Prec. | Avg. Succ. |" in table
    good_row = next(line for line in table.splitlines() if line.startswith("| good |"))
    assert good_row.count("**") == 12  # best in all six columns
    # Per sequence: the good tracker is exact (IoU 1 passes 20 of the 21 thresholds 0, 0.05 … 1; P@20 1); the
    # poor one is 15 px off in x and y on a 40-px square: IoU 25·25/(2·1600 − 625) = 0.243 passes 5 of them
    # (0 … 0.2), and its centre error of 21.2 px is over 20.
    section = table.split("## UAV123: per sequence, AUC / P@20\n", 1)[1].strip().split("\n\n", 1)[0]
    assert section.splitlines()[0] == "| Sequence | good AUC / P@20 | poor AUC / P@20 |"
    assert "| square_a | 95.2 / 100.0 | 23.8 / 0.0 |" in section.splitlines()
    scores = json.loads((out / "scores.json").read_text())
    assert scores["good"]["uav123"]["overall"]["auc"] == pytest.approx(20 / 21)
    assert scores["poor"]["uav123"]["overall"]["convention"] == "pysot"
    assert "\\textbf{95.2}" in (out / "table.tex").read_text()


def test_withheld_ground_truth_is_refused(tmp_path):
    test = tmp_path / "test"
    write_rows(test / "GOT-10k_Test_000001/groundtruth.txt", [[1, 2, 3, 4]])
    (test / "list.txt").write_text("GOT-10k_Test_000001\n")
    for i in (1, 2, 3):
        write_jpg(test / "GOT-10k_Test_000001" / f"{i:08d}.jpg")
    seqs = BENCHMARKS["got10k_test"].load(tmp_path, "test")
    with pytest.raises(ValueError, match="only be scored by the benchmark's server"):
        report.score_results(report.ResultSet("t", "got10k_test", tmp_path), seqs)


def test_the_python_api_gives_what_the_command_writes(tmp_path, bench, capsys):
    from bdtrack.evaluation import Report, analyze

    root, gt = bench
    for tracker, shift in (("good", 0.0), ("poor", 15.0)):
        for name, boxes in gt.items():
            write_result(tmp_path / "res" / tracker / "uav123", name, boxes + [shift, shift, 0, 0])
    rep = analyze(tmp_path / "res", "uav123", roots=root, convention="pysot")
    assert isinstance(rep, Report) and [s.tracker for s in rep.scores] == ["good", "poor"]
    assert rep.scores[0].summary.auc == pytest.approx(20 / 21) and rep.sequence_names == set(gt)
    argv = [str(tmp_path / "res"), "--dataset", "uav123", "--root", str(root), "--convention", "pysot"]
    assert run_analyze([*argv, "--out", str(tmp_path / "cli"), "--no-plots"]) == 0
    written = rep.write_tables(tmp_path / "api")
    assert [p.name for p in written] == ["table.md", "table.tex", "scores.json"]
    for p in written:
        assert p.read_text() == (tmp_path / "cli" / p.name).read_text()
    with pytest.raises(ValueError, match=r"'nope' .* none of the scored results"):
        rep.write_plots(tmp_path / "api", cle_sequence="nope")
    assert not list((tmp_path / "api").glob("*.png"))
    with pytest.raises(ValueError, match="2 roots for 1 datasets"):
        analyze(tmp_path / "res", "uav123", roots=[root, root])
    with pytest.raises(ValueError, match="dataset given twice"):
        analyze(tmp_path / "res", ["uav123", "uav123"])
    with pytest.raises(UsageError, match="--cle-sequence 'nope' is in none of the scored results"):
        run_analyze([*argv, "--out", str(tmp_path / "cli"), "--cle-sequence", "nope"])
