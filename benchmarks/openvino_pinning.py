"""Two one-thread OpenVINO jobs side by side, with the CPU pinning OpenVINO does by default and without it.

    python benchmarks/openvino_pinning.py [--jobs 2] [--iterations 3000]

Each job compiles the same small MLP (8 linear layers of 512, batch 64) with ``compile_config("fp32", 1)``
and times ``--iterations`` inferences; the jobs start together. Prints each job's seconds for
``ENABLE_CPU_PINNING`` left to OpenVINO (pinned) and set to False (what bdtrack's ``compile_config`` sets
below the core count), then one job alone both ways.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time


def job(pin: bool, iterations: int) -> None:
    import numpy as np
    import openvino as ov
    import torch

    from bdtrack.export.openvino import compile_config

    net = torch.nn.Sequential(*[torch.nn.Linear(512, 512) for _ in range(8)])
    conf = compile_config("fp32", 1)
    if pin:
        conf.pop("ENABLE_CPU_PINNING", None)  # OpenVINO's default
    else:
        conf["ENABLE_CPU_PINNING"] = False
    graph = ov.convert_model(net, example_input=torch.randn(64, 512))
    request = ov.Core().compile_model(graph, "CPU", conf).create_infer_request()
    x = np.random.default_rng(0).standard_normal((64, 512)).astype(np.float32)
    request.infer({0: x})
    t0 = time.perf_counter()
    for _ in range(iterations):
        request.infer({0: x})
    print(f"{time.perf_counter() - t0:.2f}", flush=True)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--iterations", type=int, default=3000)
    p.add_argument("--job", choices=("pin", "nopin"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.job:
        job(args.job == "pin", args.iterations)
        return 0
    for jobs in (args.jobs, 1):
        for mode in ("pin", "nopin"):
            cmd = [sys.executable, __file__, "--job", mode, "--iterations", str(args.iterations)]
            procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True) for _ in range(jobs)]
            seconds = [proc.communicate()[0].strip() for proc in procs]
            label = "pinned (OpenVINO's default)" if mode == "pin" else "not pinned"
            print(f"{jobs} job(s), {label}: {', '.join(seconds)} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
