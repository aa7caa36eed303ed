"""Result files, one set per sequence, compatible with the pytracking/OSTrack tools.

In a results folder of one tracker on one dataset:

* ``<seq>.txt``: one ``x,y,w,h`` per frame, frame 1 = the init box. Comma-separated floats by default;
  ``integer=True`` writes the pytracking/OSTrack format (tab-separated, truncated with ``astype(int)``).
* ``<seq>_time.txt``: seconds per frame, init frame included; only ``initialize``/``track`` are timed.
* ``<seq>_exit.txt``: BDTrack only, Transformer blocks run per frame (line 1, the init frame, is 0).
* ``<seq>_heads.txt``: BDTrack only, head evaluations per frame (line 1 is 0), written only when some frame
  called the head more than once (the patience and confidence exit policies); without it every tracked
  frame called the head once.
* ``<seq>_fallback.txt``: OpenCV peers only, 1 where the tracker failed and the last good box was kept.
* ``eval_run.json`` (``eval_run_shardIofN.json`` per shard): what ``bdtrack eval`` did; for BDTrack also
  the exit policy, the model config and a fingerprint of the weights (:func:`read_run_record`).
* ``eval_setup.json``: what decides the boxes (dataset, split, tracker and its settings), written before the
  first result; a run of another setup into a folder with results is refused (:func:`check_setup`).

A sequence name may hold ``/`` (a folder split's ``day/s1``): its files go in that subfolder, so that
``day/s1`` and ``night/s1`` keep apart. A name that would leave the results folder (absolute, or with a
``..`` part, as a hostile ``list.txt`` entry ``../../escape/victim``) is refused, as are two sequences
with one name.

``<seq>.txt`` is written last, each file atomically, so a sequence is done exactly when ``<seq>.txt``
and ``<seq>_time.txt`` exist. Readers accept commas, tabs or spaces, floats or integers, and also find
pytracking's ``uav_<seq>.txt`` names.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from collections.abc import Sequence as Seq
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bdtrack.config import ModelConfig, from_dict, parse_exit_policy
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


SETUP_FILE = "eval_setup.json"


def check_setup(folder: Path, setup: dict, overwrite: bool) -> None:
    """Refuses a results folder that holds results of another setup than ``setup`` (unless ``overwrite``);
    reads only. A folder without result files takes any setup."""
    path = folder / SETUP_FILE
    if overwrite or not path.is_file() or next(folder.rglob("*.txt"), None) is None:
        return
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"{path} cannot be read ({err}); remove it or choose another results folder") from err
    if old == setup:
        return
    flat_old, flat_new = _flat(old), _flat(setup)
    changed = [
        f"{k}: {flat_old.get(k)!r} -> {flat_new.get(k)!r}"
        for k in sorted(set(flat_old) | set(flat_new))
        if flat_old.get(k) != flat_new.get(k)
    ]
    raise ValueError(
        f"results folder {str(folder)!r} holds a run of another setup ({'; '.join(changed)}; {path}): its "
        "finished sequences would be skipped and the results mixed. Choose another --out, or pass --overwrite "
        "to rerun every sequence with this setup"
    )


def write_setup(folder: Path, setup: dict) -> None:
    """Records ``setup`` as the folder's (after :func:`check_setup`, before the first result)."""
    path = folder / SETUP_FILE
    text = json.dumps(setup, indent=2) + "\n"
    if not path.is_file() or path.read_text() != text:
        atomic_write_text(path, text)


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def box_file(folder: Path, name: str) -> Path:
    return Path(folder) / f"{check_name(name, folder)}.txt"


def time_file(folder: Path, name: str) -> Path:
    return Path(folder) / f"{check_name(name, folder)}_time.txt"


def exit_file(folder: Path, name: str) -> Path:
    return Path(folder) / f"{check_name(name, folder)}_exit.txt"


def heads_file(folder: Path, name: str) -> Path:
    return Path(folder) / f"{check_name(name, folder)}_heads.txt"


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
    heads: Seq[int] | None = None,
) -> None:
    """Writes one sequence's files (see the module docstring), ``<seq>.txt`` last.

    ``heads`` is written only when some frame called the head more than once; otherwise a heads file left
    by an earlier run of this sequence is removed, since its absence says one call per frame.
    """
    folder = Path(folder)
    atomic_write_text(time_file(folder, name), "".join(f"{t:.8f}\n" for t in times))
    if exits is not None:
        atomic_write_text(exit_file(folder, name), "".join(f"{int(e)}\n" for e in exits))
    if heads is not None and any(int(h) > 1 for h in heads):
        atomic_write_text(heads_file(folder, name), "".join(f"{int(h)}\n" for h in heads))
    else:
        heads_file(folder, name).unlink(missing_ok=True)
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
    """The ``<stem>_<suffix>.txt`` file beside a result (``time``, ``exit``, ``heads``, ``fallback``), or None.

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


RUN_RECORD_GLOB = "eval_run*.json"


@dataclass(frozen=True)
class RunRecord:
    """The BDTrack network behind a results folder, as its ``eval_run*.json`` records it.

    Attributes:
        exit_policy: The exit policy of the run (``dynamic``, ``fixed:9``, ``patience:2``, ...).
        weights: The weights file given to ``bdtrack eval`` (None: the bundled model).
        fingerprint: A hash of the network's tensors, not of its config: the same weights under another
            exit threshold (``bdtrack calibrate``'s copy) share it. None in records written before it was.
        model_config: The network's config, or None in records written before it was.
        files: The record files read.
    """

    exit_policy: str
    weights: str | None
    fingerprint: str | None
    model_config: ModelConfig | None
    files: tuple[str, ...]

    @property
    def network(self) -> str:
        """What identifies the network: the fingerprint, else the weights path (``bundled`` for None)."""
        return self.fingerprint or self.weights or "bundled"


def _policy_of(record: dict, path: Path) -> str:
    if "exit_policy" in record:
        policy = str(record["exit_policy"])
    else:  # older records: the last exit_policy override of the tracker spec, else TrackConfig's default
        overrides = [o for o in record.get("tracker_spec", {}).get("track_overrides", []) if "=" in o]
        policies = [o.split("=", 1)[1] for o in overrides if o.split("=", 1)[0] == "exit_policy"]
        policy = policies[-1] if policies else "dynamic"
    parse_exit_policy(policy, source=f"exit policy in {path}")
    return policy


def read_run_record(folder: Path) -> RunRecord | None:
    """The BDTrack run record of a results folder, or None when it has none (another tracker's results, or
    results written by hand).

    Raises:
        ValueError: a record is not JSON, or two records (shards, reruns) name different exit policies or
            networks: their frames cannot be scored as one run.
    """
    paths = sorted(Path(folder).glob(RUN_RECORD_GLOB))
    found: list[tuple[Path, RunRecord]] = []
    for path in paths:
        try:
            record = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"run record {path} is not JSON: {err}") from None
        spec = record.get("tracker_spec") or {}
        if spec.get("kind") != "bdtrack":
            continue
        cfg = record.get("model_config")
        found.append(
            (
                path,
                RunRecord(
                    exit_policy=_policy_of(record, path),
                    weights=spec.get("weights"),
                    fingerprint=record.get("weights_fingerprint"),
                    model_config=None if cfg is None else from_dict(ModelConfig, cfg, where=f"model config in {path}"),
                    files=(str(path),),
                ),
            )
        )
    if not found:
        return None
    first_path, first = found[0]
    for path, other in found[1:]:
        # Weights are compared by fingerprint where both records have one (a copied file keeps it).
        both = first.fingerprint is not None and other.fingerprint is not None
        for what in ("exit_policy", "fingerprint" if both else "weights"):
            if getattr(other, what) != getattr(first, what):
                raise ValueError(
                    f"results in {folder}: {first_path.name} and {path.name} record different "
                    f"{what.replace('_', ' ')} ({getattr(first, what)!r} and {getattr(other, what)!r}); "
                    "keep each run in its own results folder"
                )
    config = next((r.model_config for _, r in found if r.model_config is not None), None)
    fingerprint = next((r.fingerprint for _, r in found if r.fingerprint is not None), None)
    return RunRecord(first.exit_policy, first.weights, fingerprint, config, tuple(str(p) for p, _ in found))
