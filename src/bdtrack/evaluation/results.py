"""Result files, one set per sequence, compatible with the pytracking/OSTrack tools.

In a results folder of one tracker on one dataset:

* ``<seq>.txt``: one ``x,y,w,h`` per frame, frame 1 = the init box. Comma-separated floats by default;
  ``integer=True`` writes the pytracking/OSTrack format (tab-separated, truncated with ``astype(int)``).
* ``<seq>_time.txt``: seconds per frame, init frame included; only ``initialize``/``track`` are timed.
* ``<seq>_exit.txt``: BDTrack only, Transformer blocks run per frame (line 1, the init frame, is 0).
* ``<seq>_fallback.txt``: OpenCV peers only, 1 where the tracker failed and the last good box was kept.

A sequence name may hold ``/`` (a folder split's ``day/s1``): its files go in that subfolder, so that
``day/s1`` and ``night/s1`` keep apart. A name that would leave the results folder (absolute, or with a
``..`` part, as a hostile ``list.txt`` entry ``../../escape/victim``) is refused, as are two sequences
with one name.

``<seq>.txt`` is written last, each file atomically, so a sequence is done exactly when ``<seq>.txt``
and ``<seq>_time.txt`` exist. Readers accept commas, tabs or spaces, floats or integers, and also find
pytracking's ``uav_<seq>.txt`` names.
"""

from __future__ import annotations

from collections.abc import Iterable
from collections.abc import Sequence as Seq
from pathlib import Path

import numpy as np

from bdtrack.data.annotations import read_boxes, write_boxes
from bdtrack.data.sequence import escapes
from bdtrack.utils.io import atomic_write_text

RESULT_PREFIXES = ("", "uav_")


def check_name(name: str, folder: Path | str = "the results folder") -> str:
    """``name`` if its result files stay inside the results folder, else ValueError naming it."""
    if escapes(name):
        raise ValueError(
            f"sequence name {name!r} would put its result files outside {str(folder)!r}; "
            "a name must be a relative path without '..'"
        )
    return name


def check_names(names: Iterable[str], folder: Path | str) -> None:
    """Every name stays inside ``folder`` and no two name one result file (compared without case, as
    case-insensitive file systems do)."""
    seen: dict[str, str] = {}
    for name in names:
        check_name(name, folder)
        key = name.casefold()
        if key in seen:
            both = repr(name) if seen[key] == name else f"{seen[key]!r} and {name!r}"
            raise ValueError(
                f"two sequences are named {both}: they would share one result file in {str(folder)!r}; give "
                "each sequence its own name (a folder split can name sequences by their path, day/s1 and night/s1)"
            )
        seen[key] = name


def box_file(folder: Path, name: str) -> Path:
    return Path(folder) / f"{check_name(name, folder)}.txt"


def time_file(folder: Path, name: str) -> Path:
    return Path(folder) / f"{check_name(name, folder)}_time.txt"


def exit_file(folder: Path, name: str) -> Path:
    return Path(folder) / f"{check_name(name, folder)}_exit.txt"


def fallback_file(folder: Path, name: str) -> Path:
    return Path(folder) / f"{check_name(name, folder)}_fallback.txt"


def is_done(folder: Path, name: str) -> bool:
    return box_file(folder, name).is_file() and time_file(folder, name).is_file()


def write_sequence(
    folder: Path,
    name: str,
    boxes: np.ndarray,
    times: Seq[float],
    exits: Seq[int] | None = None,
    fallbacks: Seq[int] | None = None,
    integer: bool = False,
) -> None:
    """Writes one sequence's files (see the module docstring), ``<seq>.txt`` last."""
    folder = Path(folder)
    atomic_write_text(time_file(folder, name), "".join(f"{t:.8f}\n" for t in times))
    if exits is not None:
        atomic_write_text(exit_file(folder, name), "".join(f"{int(e)}\n" for e in exits))
    if fallbacks is not None:
        atomic_write_text(fallback_file(folder, name), "".join(f"{int(f)}\n" for f in fallbacks))
    write_boxes(box_file(folder, name), boxes, integer=integer, sep="\t" if integer else ",")


def find_result(folder: Path, name: str) -> Path | None:
    """``<seq>.txt`` (or pytracking's ``uav_<seq>.txt``) in ``folder``, or None."""
    check_name(name, folder)
    for prefix in RESULT_PREFIXES:
        path = Path(folder) / f"{prefix}{name}.txt"
        if path.is_file():
            return path
    return None


def read_result(path: Path) -> np.ndarray:
    """Boxes from a result file in any of the standard formats."""
    return read_boxes(path)


def _numbers(path: Path) -> np.ndarray:
    text = path.read_text().replace(",", " ").split()
    try:
        return np.asarray([float(v) for v in text], dtype=np.float64)
    except ValueError:
        raise ValueError(f"{path} is not a list of numbers") from None


def read_companion(box_path: Path, suffix: str) -> np.ndarray | None:
    """The ``<stem>_<suffix>.txt`` file beside a result (``time``, ``exit``, ``fallback``), or None.

    Also looks in a ``times/`` subfolder for time files (got10k's layout).
    """
    box_path = Path(box_path)
    for path in (
        box_path.with_name(f"{box_path.stem}_{suffix}.txt"),
        box_path.parent / "times" / f"{box_path.stem}_{suffix}.txt",
    ):
        if path.is_file():
            return _numbers(path)
    return None
