"""``eed bench NAME``: benchmarks that print JSON and compare variants side by side in one run
(ratios), because this machine is noisy. Each benchmark is a module with ``add_arguments`` and
``run``; they are imported lazily."""

from __future__ import annotations

import importlib
import sys

BENCHMARKS = {
    "sim": "eed.bench.sim",      # control steps per second of the MuJoCo replica (issue: replica)
    "pmpc": "eed.bench.pmpc",    # pMPC iteration and plan time, fast vs readable (issue: LGM-FF)
    "loop": "eed.bench.loop",    # real-time control-step timing (issue: hardware)
    "view": "viz.bench",         # learning-loop step timing with and without the viewer (viser)
    "stalls": "eed.bench.stalls",  # how often the machine itself stops (issue: hardware)
    "work": "eed.bench.work",      # how often the same fixed work runs many times slower (hardware)
}


import argparse


def add_arguments(parser) -> None:
    parser.add_argument("name", choices=sorted(BENCHMARKS), help="which benchmark")
    parser.add_argument("rest", nargs=argparse.REMAINDER, help="arguments of that benchmark")


def run(args) -> int:
    module_name = BENCHMARKS[args.name]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and module_name.startswith(exc.name):
            print(f"eed bench {args.name}: not available yet ({module_name} is missing)", file=sys.stderr)
            return 2
        raise
    parser = argparse.ArgumentParser(prog=f"eed bench {args.name}")
    module.add_arguments(parser)
    return int(module.run(parser.parse_args(args.rest)) or 0)
