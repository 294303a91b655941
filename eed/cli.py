"""The ``eed`` command line. Each sub-command lives in its own module and is imported lazily, so
that ``eed --help`` is fast and a missing optional part gives a clear message, not a traceback.

A command module provides ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# One BLAS thread unless the user set one: the model's matrices (M = 100) gain nothing from threads,
# and a seed's run is only reproducible for a fixed thread count (floating-point summation order; a
# 480 s run with 2 threads diverged from the 1-thread run of the same seed in its second trial).
# Set before numpy is first imported (the sub-commands import it lazily).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

COMMANDS: dict[str, tuple[str, str]] = {
    "learn": ("eed.learning.cli_learn", "learn to walk from scratch (MBRL loop, Fig. 4)"),
    "evaluate": ("eed.learning.cli_evaluate", "run evaluation trials on a saved run's models"),
    "diagnose": ("eed.studies.cli_diagnose", "out-of-sample model error per state dimension"),
    "view": ("viz.cli", "live browser view (viser) of a run or a replay"),
    "bench": ("eed.bench", "benchmarks that print JSON (sim, pmpc, loop, view, stalls, work)"),
    "reproduce": ("eed.reproduce", "reproduce the paper's Table II and Figs. 5-10"),
    "hardware": ("hardware.cli", "hardware emulator and robot tools"),
    "info": ("eed.cli_info", "print the parameters with their symbols, units and sources"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="eed", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        if argv and argv[0] not in ("-h", "--help"):
            parser.print_help(sys.stderr)
            print(f"\need: unknown command {argv[0]!r}", file=sys.stderr)
            return 2
        parser.print_help()
        return 0
    name, rest = argv[0], argv[1:]
    module_name, help_text = COMMANDS[name]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and module_name.startswith(exc.name):
            print(f"eed {name}: not available in this build ({module_name} is missing)", file=sys.stderr)
            return 2
        raise
    cmd = argparse.ArgumentParser(prog=f"eed {name}", description=help_text)
    module.add_arguments(cmd)
    args = cmd.parse_args(rest)
    return int(module.run(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
