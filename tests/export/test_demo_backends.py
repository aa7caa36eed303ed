"""``bdtrack demo --backend/--precision`` runs BDTrack in an exported runtime and says which it used."""

import pytest
from tests.conftest import tiny_model_config

from bdtrack.cli.main import main
from bdtrack.models import build_model
from bdtrack.models.checkpoint import save_model


@pytest.mark.parametrize("backend", ["onnxruntime", "openvino", "auto"])
def test_demo_runs_an_exported_backend(backend, tmp_path, capsys):
    weights = save_model(build_model(tiny_model_config()).eval(), tmp_path / "tiny.safetensors")
    out = tmp_path / "demo"
    args = ["demo", "--source", "synthetic", "--weights", str(weights), "--frames", "8", "--size", "160x96"]
    args += ["--out", str(out)]
    args += ["--backend", backend, "--precision", "fp32", "--export-dir", str(tmp_path / "export")]
    assert main(args) == 0
    printed = capsys.readouterr().out
    if backend == "auto":
        folder = tmp_path / "export"
        why = f"OpenVINO is installed, the fastest CPU backend; exported the network to {folder}"
        assert f"backend openvino (auto: {why}), precision fp32" in printed
    else:
        assert f"backend {backend}, precision fp32" in printed
    assert "| BDTrack (dynamic)" in printed and "| BDTrack (full)" in printed
    assert (tmp_path / "export" / "manifest.json").is_file()
    for name in ("demo.mp4", "success.png", "precision.png", "results/bdtrack_dynamic/demo.txt"):
        assert (out / name).stat().st_size > 0, name
    assert len((out / "results" / "bdtrack_full" / "demo.txt").read_text().splitlines()) == 8


def test_demo_refuses_an_unknown_backend(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["demo", "--backend", "tensorrt"])
    assert exit_info.value.code == 2
    assert "tensorrt" in capsys.readouterr().err


def test_the_cli_offers_the_backends_that_exist():
    from bdtrack.cli.options import BACKENDS as CLI_BACKENDS
    from bdtrack.tracking.backend import BACKENDS

    assert CLI_BACKENDS == BACKENDS
