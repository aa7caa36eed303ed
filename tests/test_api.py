"""The package's top level: ``from bdtrack import Tracker`` and the evaluation entry point, loaded lazily."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from tests.evaluation.eval_layouts import moving_square_benchmark

import bdtrack

REPO = Path(__file__).resolve().parents[1]


def _python(code: str) -> str:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO / "src")}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_top_level_names_load_on_first_use():
    out = _python(
        "import sys, bdtrack\n"
        "print('torch' in sys.modules, 'cv2' in sys.modules)\n"
        "from bdtrack import Tracker\n"
        "import bdtrack.tracking\n"
        "print(Tracker is bdtrack.tracking.Tracker, 'Tracker' in dir(bdtrack), 'torch' in sys.modules)\n"
    )
    assert out.split("\n")[:2] == ["False False", "True True True"]
    assert set(bdtrack.__all__) == {*bdtrack._LAZY, "__version__"}


def test_help_of_every_command_imports_no_torch():
    out = _python(
        "import sys\n"
        "from bdtrack.cli.main import build_parser\n"
        "parser = build_parser()\n"
        "sub = next(a for a in parser._actions if a.dest == 'command')\n"
        "texts = [p.format_help() for p in sub.choices.values()]\n"
        "print(','.join(sub.choices), 'torch' in sys.modules, 'cv2' in sys.modules)\n"
    )
    names, torch_loaded, cv2_loaded = out.split()
    assert {"track", "pick", "eval", "train", "export"} <= set(names.split(","))
    assert torch_loaded == "False" and cv2_loaded == "False"


def test_unknown_top_level_name_is_an_attribute_error():
    try:
        bdtrack.Trackr  # noqa: B018
    except AttributeError as err:
        assert str(err) == "module 'bdtrack' has no attribute 'Trackr'"
    else:
        raise AssertionError("bdtrack.Trackr resolved")


def test_python_evaluation_as_the_readme_shows(tmp_path):
    gt = moving_square_benchmark(tmp_path / "UAV123", n=12)
    from bdtrack import TrackerSpec, evaluate, load_dataset

    sequences = load_dataset("uav123", tmp_path / "UAV123")
    summary = evaluate(sequences, TrackerSpec("opencv", "csrt"), tmp_path / "results", threads=1, progress=False)
    assert [o.name for o in summary.done] == ["square_a", "square_b"] and not summary.failed
    boxes = np.loadtxt(tmp_path / "results" / "square_a.txt", delimiter=",")
    assert boxes.shape == (12, 4)
    np.testing.assert_allclose(boxes[0], gt["square_a"][0])
