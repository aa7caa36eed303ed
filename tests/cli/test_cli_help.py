"""Every command explains itself, shares its common flags, and ends usage errors with status 2."""

from __future__ import annotations

import argparse
import shlex

import pytest

from bdtrack.cli import options
from bdtrack.cli.main import build_parser, main
from bdtrack.config import ModelConfig


def _commands(parser: argparse.ArgumentParser, path: str = "bdtrack"):
    """(command path, parser) of every subcommand, nested ones (``data check``) included."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield f"{path} {name}", sub
                yield from _commands(sub, f"{path} {name}")


COMMANDS = dict(_commands(build_parser()))


def test_every_command_is_listed():
    assert {"bdtrack track", "bdtrack pick", "bdtrack eval", "bdtrack data check", "bdtrack data synth"} <= set(
        COMMANDS
    )


@pytest.mark.parametrize("path", sorted(COMMANDS))
def test_help_has_a_description_and_examples_that_parse(path, tmp_path, monkeypatch):
    parser = COMMANDS[path]
    assert parser.description and len(parser.description) > 40
    help_text = parser.format_help()
    assert "\nexamples:\n  " in help_text
    monkeypatch.chdir(tmp_path)
    (tmp_path / "init.txt").write_text("10,20,30,40\n")  # what the examples' --init @init.txt reads
    examples = parser.epilog.split("\n")[1:]
    assert examples
    for line in examples:
        for k, part in enumerate(line.split("#")[0].split("&&")):
            words = shlex.split(part)
            argv = words[words.index("bdtrack") + 1 :]  # also after "torchrun ... -m"
            assert k or " ".join(["bdtrack", *argv]).startswith(path), line
            build_parser().parse_args(argv)  # raises SystemExit on an example that does not parse


def _option(parser, flag):
    return next((a for a in parser._actions if flag in a.option_strings), None)


@pytest.mark.parametrize(
    "flag",
    [
        "--threads",
        "--device",
        "--backend",
        "--precision",
        "--export-dir",
        "--model",
        "--trust-pickle",
        "--exit-policy",
        "--no-progress",
    ],
)
def test_shared_flags_mean_the_same_in_every_command(flag):
    found = {path: a for path, p in COMMANDS.items() if (a := _option(p, flag)) is not None}
    assert len(found) >= 2, f"{flag} in {sorted(found)}"
    for path, action in found.items():
        if flag == "--threads":
            assert action.type is options.threads_value and action.metavar == "N|auto|all", path
            assert "auto = half the usable cores, at most 4" in action.help, path
            assert action.default in ("auto", "all"), path
        elif flag == "--device":
            assert action.help.startswith("where the PyTorch network runs: auto (CUDA when available"), path
        elif flag == "--backend":
            assert tuple(action.choices) == options.BACKENDS and action.default == "auto", path
        elif flag == "--precision":
            # track and demo run the fastest precision of the CPU by default; eval keeps fp32, so that its
            # scores do not depend on the CPU they came from.
            if path in ("bdtrack track", "bdtrack demo"):
                assert tuple(action.choices) == ("auto", *options.PRECISIONS) and action.default == "auto", path
                assert "auto: bf16 where the CPU has bf16 units" in action.help, path
            else:
                assert tuple(action.choices) == options.PRECISIONS and action.default == "fp32", path
        elif flag == "--export-dir":
            assert action.help == "where an exported backend keeps its files (default: the cache)", path
        elif flag == "--model":
            assert action.default == ModelConfig().name == "bdtrack_deit_tiny", path
        elif flag == "--trust-pickle":
            assert action.default is False and action.help == "allow unpickling OSTrack/AVTrack checkpoints", path
        elif flag == "--exit-policy":
            assert action.type is options.exit_policy_value and action.default == "dynamic", path
            assert action.help == "dynamic, full, fixed:k, patience:t or confidence:s (default: dynamic)", path
        else:
            assert action.default is False and action.help == "no progress bar", path
    if flag == "--threads":
        assert {"bdtrack track", "bdtrack eval", "bdtrack demo", "bdtrack bench", "bdtrack profile"} <= set(found)
    if flag == "--model":
        assert {"bdtrack track", "bdtrack eval", "bdtrack export", "bdtrack bench", "bdtrack profile"} <= set(found)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["analyze", "r", "--dataset", "uav123", "--dataset", "uav123"], "--dataset given twice"),
        (["bench", "--backends", "tensorrt"], "--backends: 'tensorrt' is not one of torch, onnxruntime, openvino"),
        (["train", "cpu_small", "--data-root", "got10k"], "--data-root 'got10k' is not of the form NAME=PATH"),
        (
            ["eval", "--dataset", "uav123", "--tracker", "opencv:kcf", "--precision", "bf16"],
            "--precision bf16 given, but --tracker opencv:kcf has no network",
        ),
        (
            ["eval", "--dataset", "uav123", "--tracker", "opencv:kcf", "-o", "redetect=false"],
            "-o redetect=false given, but --tracker opencv:kcf has no options",
        ),
        (
            ["eval", "--dataset", "uav123", "--tracker", "dcf", "-o", "window=2"],
            "-o 'window=2': not KEY=VALUE with KEY an option of the dcf tracker (search_factor, ",
        ),
        (
            ["eval", "--dataset", "uav123", "--tracker", "dcf", "-o", "state_window=two"],
            "-o 'state_window=two': 'two' is not an integer",
        ),
        (
            ["eval", "--dataset", "uav123", "--tracker", "dcf", "-o", "state_window=0"],
            "-o: DCFTracker: state_window=0 must be an integer of at least 1",
        ),
    ],
)
def test_usage_errors_found_after_parsing_exit_with_2_like_argparse(argv, message, capsys):
    assert main(argv) == options.EXIT_USAGE == 2
    err = capsys.readouterr().err
    assert err.startswith(f"usage: bdtrack {argv[0]}") and f"bdtrack {argv[0]}: error: {message}" in err


def test_argparse_usage_errors_exit_with_2(capsys):
    with pytest.raises(SystemExit) as usage:
        main(["eval", "--dataset", "uav123", "--workers", "0"])
    assert usage.value.code == 2 and "argument --workers: '0' must be at least 1" in capsys.readouterr().err


def test_exit_statuses_are_documented():
    help_text = build_parser().format_help()
    for status in ("0 done", "1 failed while working", "2 usage error", "128+N stopped by signal N"):
        assert status in " ".join(help_text.split())
