"""bdtrack.config: YAML files, dotted overrides and the errors that name the key and the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from bdtrack.config import ConfigError, ModelConfig, TrackConfig, load_config


def test_load_config_reads_yaml_then_applies_overrides(tmp_path: Path) -> None:
    path = tmp_path / "model.yaml"
    path.write_text("n_enf: 5\nexit_eps: 0.1\n")
    cfg = load_config(ModelConfig, path, ["exit_lambda=0.5", "template_size=64"])
    assert (cfg.n_enf, cfg.exit_eps, cfg.exit_lambda, cfg.template_size) == (5, 0.1, 0.5, 64)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert load_config(TrackConfig, empty) == TrackConfig()


def test_load_config_errors_name_the_key_and_the_file(tmp_path: Path) -> None:
    path = tmp_path / "model.yaml"
    path.write_text("n_enf: 5\nheads: 3\n")
    with pytest.raises(ConfigError, match=rf"unknown key\(s\) heads in {path}"):
        load_config(ModelConfig, path)
    path.write_text("n_enf: 13\n")
    with pytest.raises(ConfigError, match=rf"model.n_enf=13 must lie in \[0, depth=12\] \(in {path}\)"):
        load_config(ModelConfig, path)
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(ModelConfig, tmp_path / "missing.yaml")
    path.write_text("n_enf: 5\n")
    with pytest.raises(ConfigError, match="override 'n_enf' is not of the form key=value"):
        load_config(ModelConfig, path, ["n_enf"])


def test_malformed_yaml_override_is_a_message() -> None:
    from bdtrack.training.config import RunConfig, load_run_config

    with pytest.raises(ConfigError, match=r"override 'data.datasets=\[\{name:': the value '\[\{name:' is not valid"):
        load_run_config("cpu_small", ["data.datasets=[{name:"])
    assert isinstance(load_run_config("cpu_small", ["train.lr=2e-4"]), RunConfig)


@pytest.mark.parametrize("text", ["inf", "-inf", ".inf", "nan", ".nan", "1e999"])
def test_numbers_must_be_finite(text: str) -> None:
    from bdtrack.config import apply_overrides

    with pytest.raises(ConfigError, match="search_factor must be a finite number, got "):
        apply_overrides(TrackConfig, TrackConfig(), [f"search_factor={text}"])
    assert apply_overrides(TrackConfig, TrackConfig(), ["search_factor=4.5"]).search_factor == 4.5


def test_eval_with_an_infinite_override_is_refused_before_any_sequence(tmp_path: Path, capsys) -> None:
    from tests.evaluation.eval_layouts import moving_square_benchmark

    from bdtrack.cli.main import main

    moving_square_benchmark(tmp_path / "bench", n=3)
    argv = ["eval", "--dataset", "uav123", "--root", str(tmp_path / "bench"), "-o", "search_factor=inf"]
    assert main([*argv, "--out", str(tmp_path / "res"), "--no-progress"]) == 1
    assert "search_factor must be a finite number, got 'inf'" in capsys.readouterr().err
    assert not (tmp_path / "res").exists()


def test_track_config_layers_package_model_changes_and_overrides():
    from bdtrack.config import track_config

    assert track_config() == TrackConfig()
    stored = {"lost_threshold": 0.3, "size_lr": 0.5}
    cfg = track_config(stored, ["size_lr=0.2"], exit_policy="full")
    assert (cfg.lost_threshold, cfg.size_lr, str(cfg.exit_policy)) == (0.3, 0.2, "full")
    assert cfg.uncertain_threshold == TrackConfig().uncertain_threshold  # not stored: the package default
    assert stored == {"lost_threshold": 0.3, "size_lr": 0.5}  # not changed in place
    with pytest.raises(ConfigError, match=r"track\.size_lr=1\.5 must lie in"):
        track_config(stored, ["size_lr=1.5"])
