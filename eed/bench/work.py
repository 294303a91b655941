"""``eed bench work [--seconds 60] [--json]``: how often the same fixed work runs many times slower
(issue: hardware).

The slow-window probe of :mod:`hardware.slowwork`, one process per CPU, none of eed's code: every
25 ms a block of pure-interpreter arithmetic calibrated to ``--work-ms`` (2 ms, about the control
loop's work between a frame and its command) runs and its own CPU time is recorded. Prints
``{"seconds", "work_ms", "factor", "period_s", "cpus": [{"cpu", "policy", "iterations", "blocks",
"cpu_ms": {"median", "p99", "max"}, "wall_ms": {...}, "slow_blocks", "slow_windows",
"longest_window_s", "blocks_over_25ms_wall", "windows"}]}``. A slow block (CPU time over 5x the
median) on an otherwise idle machine is the machine, not the code: run it beside nothing else.
"""

from __future__ import annotations

import json


def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=60.0, help="how long to probe (s)")
    parser.add_argument("--work-ms", type=float, default=2.0, help="the block's calibrated CPU time (ms)")
    parser.add_argument("--priority", type=int, default=50, help="SCHED_FIFO priority of the probes")
    parser.add_argument("--json", action="store_true", help="(the output is always JSON)")


def run(args) -> int:
    from hardware.slowwork import work_check

    if not args.seconds > 0:
        raise SystemExit("eed bench work: --seconds must be positive")
    if not args.work_ms > 0:
        raise SystemExit("eed bench work: --work-ms must be positive")
    print(json.dumps(work_check(args.seconds, priority=args.priority, work_ms=args.work_ms)))
    return 0
