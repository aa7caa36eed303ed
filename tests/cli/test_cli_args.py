"""Command-line values that are wrong are refused by the parser with the value in the message."""

from __future__ import annotations

import argparse

import pytest

from bdtrack.cli import data_synth, demo


def parser_with(module) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bdtrack")
    module.add_parser(parser.add_subparsers())
    return parser


@pytest.mark.parametrize("module, command", [(demo, ["demo"]), (data_synth, ["synth", "--out", "x"])])
def test_frame_size_is_parsed_and_bad_values_are_named(module, command, capsys: pytest.CaptureFixture[str]) -> None:
    parser = parser_with(module)
    assert parser.parse_args(command).size == (640, 360)
    assert parser.parse_args([*command, "--size", "320X180"]).size == (320, 180)
    for bad in ("640", "640x", "0x360"):
        with pytest.raises(SystemExit) as exit_info:
            parser.parse_args([*command, "--size", bad])
        assert exit_info.value.code == 2 and f"--size {bad!r}" in capsys.readouterr().err
