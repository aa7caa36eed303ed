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
