"""Writes a bundled model: the last stage's newest checkpoint as float16 safetensors, with every stage's
resolved run config and command line in the file's metadata (what ``src/bdtrack/assets/`` ships).

    python benchmarks/bundle_model.py runs/synth_mbrv runs/synth2_mbrv runs/synth3_mbrv --out bdtrack_synth.safetensors

Stages are the run folders in training order; each later one must have started ``--init-from`` a
checkpoint of the one before (checked).
"""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path

from bdtrack.models.checkpoint import save_model
from bdtrack.training.checkpoint import network_from_run


def _stage(run: Path) -> tuple[str, dict]:
    """The run's resolved config text and its environment record (command line, resume)."""
    config, env = run / "config.yaml", run / "env.json"
    for path in (config, env):
        if not path.is_file():
            raise FileNotFoundError(f"run folder {str(run)!r} has no {path.name}: is it a bdtrack run?")
    return config.read_text(), json.loads(env.read_text())


def _check_chain(runs: list[Path], configs: list[str]) -> list[str]:
    """Each later stage must have started from a checkpoint of the stage before it, directly or through
    ``benchmarks/resample_model.py`` (its ``resampled_from`` metadata). Returns the resampling steps."""
    import yaml

    from bdtrack.models.checkpoint import read_checkpoint

    steps = []
    for prev, run, text in zip(runs, runs[1:], configs[1:], strict=False):
        init = yaml.safe_load(text)["train"].get("init_from") or ""
        source = init
        if init and Path(init).is_file():
            meta = read_checkpoint(init)[2]
            if "resampled_from" in meta:
                source = meta["resampled_from"]
                steps.append(f"{run.name} started from {init}, {source} carried to its crop sizes by resample_model.py")
        if Path(source).resolve().parent.parent != prev.resolve():
            raise SystemExit(f"stage {run} started from {init!r}, not from a checkpoint of the stage before ({prev})")
    return steps


def _datasets(config_text: str) -> str:
    """What the stage trained on, from the synthetic roots' meta.json (seed, sequences, frames)."""
    import yaml

    parts = []
    for ds in yaml.safe_load(config_text)["data"]["datasets"]:
        if not ds["root"]:
            parts.append(f"{ds['name']} at the default root ($BDTRACK_DATA)")
            continue
        meta = Path(ds["root"]) / "meta.json"
        if meta.is_file():
            m = json.loads(meta.read_text())
            s = m["settings"]
            photos = f", {s['photos']} photos" if "photos" in s else ""
            parts.append(f"{s['split']} split seed {s['seed']}{photos}, {len(m['sequences'])} x {s['frames']} frames")
        else:
            parts.append(f"{ds['name']} at {ds['root']}")
    return "; ".join(parts)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", type=Path, help="run folders, first stage first")
    p.add_argument("--out", required=True, type=Path, help="output .safetensors")
    p.add_argument(
        "--checkpoint", type=Path, help="this checkpoint of the last stage instead of its newest (e.g. an epoch's end)"
    )
    p.add_argument(
        "--drop-gates",
        action="store_true",
        help="ship without exit gates (model.deem=false: full depth) when the chain has not trained them yet",
    )
    args = p.parse_args()

    stages = [_stage(run) for run in args.runs]
    resampled = _check_chain(args.runs, [config for config, _ in stages])
    if args.checkpoint is not None and args.checkpoint.resolve().parent.parent != args.runs[-1].resolve():
        raise SystemExit(f"--checkpoint {args.checkpoint} is not a checkpoint of the last stage {args.runs[-1]}")
    net, ckpt, trained = network_from_run(args.checkpoint or args.runs[-1])
    extra = {"source_checkpoint": ckpt.name, **trained}
    if resampled:
        extra["resampled"] = json.dumps(resampled)
    if args.drop_gates:
        import dataclasses

        from bdtrack.models import build_model

        state = {k: v for k, v in net.state_dict().items() if not k.startswith("exit_gates.")}
        net = build_model(dataclasses.replace(net.cfg, deem=False))
        net.load_state_dict(state)
        extra["exit_gates"] = "dropped: the chain has not trained them yet (model.deem=false, full depth)"
    commands = []
    for i, (config_text, env) in enumerate(stages, 1):
        extra[f"run_config_stage{i}"] = config_text
        extra[f"trained_on_stage{i}"] = _datasets(config_text)
        command = shlex.join(["bdtrack", *env["argv"][1:]])
        if env.get("resumed_from"):  # the last start of the run; its run_config is the whole recipe
            command += f"  # resumed from {env['resumed_from']}"
        commands.append(command)
    extra["training_commands"] = json.dumps(commands)
    out = save_model(net, args.out, half=True, extra_metadata=extra)
    print(f"{out}: {len(stages)} stages, weights of {ckpt} (float16, {out.stat().st_size / 1e6:.1f} MB)")
    for c in commands:
        print(" ", c)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
