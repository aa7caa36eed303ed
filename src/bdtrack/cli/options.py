"""What the subcommands share: flags that mean the same everywhere, argument types, and usage errors.

Every subcommand is made by :func:`add_command`, with a description and at least one example. Argument
values are checked when they are parsed (``type=`` functions below), before any work; what needs several
arguments together raises :class:`UsageError`. Both end the command with exit status 2, as argparse does.
"""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path

# bdtrack.tracking.backend.BACKENDS, spelled out here so that parsing does not import torch
BACKENDS = ("auto", "torch", "onnxruntime", "openvino")
PRECISIONS = ("fp32", "bf16", "int8")
# The default preset of --model (bdtrack.config.ModelConfig().name; a test keeps them equal)
DEFAULT_MODEL = "bdtrack_deit_tiny"

# Exit statuses of every command (also in ``bdtrack --help``).
EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
EXIT_STATUS_HELP = (
    "exit status: 0 done; 1 failed while working (an unreadable file, a failed sequence); 2 usage error "
    "(a bad argument, found before any work); 128+N stopped by signal N (130 Ctrl-C, 143 SIGTERM) after "
    "writing what was done"
)


class UsageError(ValueError):
    """Arguments that do not fit together, found before any work; the command exits with status 2."""


class _HelpFormatter(argparse.HelpFormatter):
    """Wraps the description's lines, and keeps indented lines (the examples) as they are."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        lines = []
        for line in text.splitlines():
            if line.startswith(" ") or not line:
                lines.append(indent + line)
            else:
                lines.append(textwrap.fill(line, width, initial_indent=indent, subsequent_indent=indent))
        return "\n".join(lines)


def add_command(
    sub: argparse._SubParsersAction, name: str, *, help: str, description: str, examples: list[str]
) -> argparse.ArgumentParser:
    """A subcommand parser whose ``--help`` shows ``description`` and the ``examples`` (command lines)."""
    epilog = "examples:\n" + "\n".join(f"  {line}" for line in examples)
    p = sub.add_parser(
        name,
        help=help,
        description=description,
        epilog=epilog,
        formatter_class=_HelpFormatter,
    )
    p.set_defaults(command_parser=p)  # main() prints this command's usage with a UsageError
    return p


# ----------------------------------------------------------------------------------------------------
# Argument types: each names the bad value, and argparse adds the flag.


def non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is negative; give 0 or more")
    return value


def positive_int(text: str) -> int:
    value = non_negative_int(text)
    if value == 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return value


def threads_value(text: str) -> int | str:
    """``auto``, ``all`` or a number of threads >= 1."""
    if text in ("auto", "all"):
        return text
    try:
        return positive_int(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of threads >= 1, 'auto' or 'all'") from None


def output_file(text: str) -> Path:
    """A file to write: not an existing folder, not a name ending in a separator."""
    path = Path(text)
    if path.is_dir() or text.endswith(("/", "\\")):
        raise argparse.ArgumentTypeError(f"{text!r} is a folder; give a file name")
    if path.exists() and not path.is_file():
        raise argparse.ArgumentTypeError(f"{text!r} exists and is not a regular file")
    return path


def exit_policy_value(text: str) -> str:
    """``dynamic``, ``full`` or ``fixed:k``."""
    from bdtrack.config import parse_exit_policy

    try:
        parse_exit_policy(text, source="")
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err).strip()) from None
    return text


def tracker_value(text: str) -> str:
    """``bdtrack``, ``correlation`` (the training-free baseline), ``dcf`` (a filter learned online on the same
    features), ``static`` (the init box held) or
    ``opencv:NAME`` (an OpenCV contrib tracker, :mod:`bdtrack.evaluation.peers`)."""
    if text in ("bdtrack", "correlation", "dcf", "static"):
        return text
    from bdtrack.evaluation.runner import parse_tracker

    try:
        kind, name = parse_tracker(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err).removeprefix("--tracker ")) from None
    return f"{kind}:{name}"


def init_box(text: str):
    """``x,y,w,h`` in pixels, or ``@FILE``: the first box of a box file (``bdtrack pick --save``'s, a
    benchmark's ground truth, or a ``bdtrack track --boxes`` file with its score and state columns)."""
    from bdtrack.data.annotations import AnnotationError, read_boxes, read_track_output
    from bdtrack.tracking.frames import InvalidBoxError, check_box, parse_box

    try:
        if not text.startswith("@"):
            return parse_box(text, "")
        path = text[1:]
        try:
            boxes = read_boxes(path)
        except AnnotationError as plain:
            try:
                boxes = read_track_output(path)[0]
            except AnnotationError:
                raise plain from None
        if len(boxes) == 0:
            raise argparse.ArgumentTypeError(f"{text!r}: the file {path!r} holds no box")
        return check_box(boxes[0], None, f"first box of {path!r}")
    except (InvalidBoxError, AnnotationError) as err:
        raise argparse.ArgumentTypeError(str(err).strip()) from None


# ----------------------------------------------------------------------------------------------------
# Shared flags: one definition each.


def add_device_argument(p: argparse.ArgumentParser, default: str | None = "auto", default_text: str = "") -> None:
    p.add_argument(
        "--device",
        default=default,
        help="where the PyTorch network runs: auto (CUDA when available, else CPU), cpu, cuda, cuda:1, ... "
        f"(default: {default_text or default})",
    )


def add_threads_argument(p: argparse.ArgumentParser, default: str = "auto", per: str = "") -> None:
    """``--threads``: CPU threads of PyTorch, ONNX Runtime, OpenVINO and OpenCV (:mod:`bdtrack.utils.threads`)."""
    p.add_argument(
        "--threads",
        type=threads_value,
        default=default,
        metavar="N|auto|all",
        help=f"CPU threads of PyTorch, ONNX Runtime, OpenVINO and OpenCV{per}: auto = half the usable cores, "
        f"at most 4 (more threads than free cores slow PyTorch several times); all = every usable core "
        f"(default: {default})",
    )


def add_backend_arguments(p: argparse.ArgumentParser, precision: str = "fp32") -> None:
    """``--backend``, ``--precision`` (and ``--export-dir``), as ``Tracker.from_weights`` takes them.
    ``precision="auto"``: the command offers ``auto`` and defaults to it (track, demo); eval keeps fp32, so
    that its scores do not depend on the CPU."""
    p.add_argument(
        "--backend",
        default="auto",
        choices=BACKENDS,
        help="what runs the network: auto = OpenVINO on the CPU when it is installed and the network exports, "
        "else PyTorch (the command prints which and why); exported backends export the network on first use "
        "and cache it (default: auto)",
    )
    auto = precision == "auto"
    p.add_argument(
        "--precision",
        default=precision,
        choices=(("auto",) if auto else ()) + PRECISIONS,
        help="network precision: bf16 in PyTorch and OpenVINO, int8 in OpenVINO (with NNCF) or ONNX Runtime "
        "(graphs quantised on first use, calibrated on the synthetic train split; backend auto picks openvino "
        "for it when NNCF is installed, else onnxruntime)"
        + (
            "; auto: bf16 where the CPU has bf16 units (AMX, AVX-512-bf16), else int8 where it has int8 dot "
            "products (VNNI, AMX-int8) and a quantiser is installed, else fp32 (the command prints what it chose)"
            if auto
            else ""
        )
        + f" (default: {precision})",
    )
    add_export_dir_argument(p)


def add_model_argument(p: argparse.ArgumentParser, help: str = "preset used when the checkpoint has no config") -> None:
    """``--model``: the preset of a network built without a config from a file (each command says when)."""
    p.add_argument("--model", default=DEFAULT_MODEL, help=help)


def add_trust_pickle_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trust-pickle", action="store_true", help="allow unpickling OSTrack/AVTrack checkpoints")


def add_checkpoint_arguments(p: argparse.ArgumentParser) -> None:
    """``--weights``, ``--model`` and ``--trust-pickle``, as ``Tracker.from_weights`` takes them (track and eval)."""
    p.add_argument(
        "--weights",
        help="checkpoint (.safetensors/.pt, or OSTrack .pth.tar with --trust-pickle); default: the bundled model, "
        "else an untrained network",
    )
    add_model_argument(p)
    add_trust_pickle_argument(p)


def add_exit_policy_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--exit-policy",
        default="dynamic",
        type=exit_policy_value,
        help="dynamic, full, fixed:k, patience:t or confidence:s (default: dynamic)",
    )


def add_track_override_argument(p: argparse.ArgumentParser, of: str = "the tracker") -> None:
    """``-o/--override KEY=VALUE`` (repeatable, into ``args.override``): TrackConfig values on top of the
    weights' own tracking defaults."""
    p.add_argument(
        "-o",
        "--override",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"TrackConfig override of {of}, on top of the weights' tracking defaults, e.g. -o redetect=false "
        "(repeatable); for the online filter (dcf), its own options (bdtrack.tracking.dcf.DCFTracker)",
    )


def add_dataset_arguments(p: argparse.ArgumentParser, dataset_help: str) -> None:
    """``--dataset`` (required), ``--root`` and ``--split`` of one benchmark, as ``get_dataset`` takes them."""
    p.add_argument("--dataset", required=True, help=dataset_help)
    p.add_argument("--root", help="dataset root (default: $BDTRACK_DATA/<default folder>)")
    p.add_argument("--split", help="split or subset (default: the benchmark's first)")


def add_progress_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_export_dir_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--export-dir", help="where an exported backend keeps its files (default: the cache)")


def add_tracker_argument(p: argparse.ArgumentParser) -> None:
    """``--tracker``: BDTrack, the correlation baseline, the static box or an OpenCV peer (track and eval)."""
    p.add_argument(
        "--tracker",
        default="bdtrack",
        type=tracker_value,
        help="bdtrack (default), correlation (the training-free ImageNet-feature baseline), dcf (a correlation "
        "filter learned online on the same features, no tracking training), static (the init box "
        "on every frame: what no tracking scores) or opencv:NAME with NAME kcf, csrt, mil, mosse, medianflow, "
        "tld, boosting",
    )


def select_sequences(sequences: list, names: str | None, where: str) -> list:
    """The sequences ``--sequences a,b`` names (all when None); a name that is not there is a usage error."""
    if not names:
        return sequences
    wanted = [s.strip() for s in names.split(",") if s.strip()]
    unknown = sorted(set(wanted) - {s.name for s in sequences})
    if unknown:
        raise UsageError(f"--sequences: {', '.join(unknown)} not in {where}")
    return [s for s in sequences if s.name in set(wanted)]


def check_network_options(args: argparse.Namespace) -> None:
    """An OpenCV tracker (``--tracker opencv:NAME``) or the correlation baseline has no network: refuses the
    options of one."""
    if args.tracker == "bdtrack":
        return
    given = [f"--weights {args.weights}"] if args.weights else []
    given += [f"--export-dir {args.export_dir}"] if args.export_dir else []
    given += [f"--backend {args.backend}"] if args.backend != "auto" else []
    given += [f"--precision {args.precision}"] if args.precision not in ("fp32", "auto") else []
    if given:
        raise UsageError(f"{', '.join(given)} given, but --tracker {args.tracker} has no network")
