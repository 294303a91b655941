"""``eed bench stalls [--seconds 30] [--json]``: how often the machine itself stops (issue: hardware).

A 40 Hz deadline miss that no code caused: the stall watch of :mod:`hardware.stalls` (a thread per
CPU at SCHED_FIFO 50 that only sleeps 1 ms and records every wake-up more than 4 ms late) run on an
otherwise idle machine. Prints ``{"seconds", "cpus": [{"cpu", "policy", "stalls_over_4ms",
"over_10ms", "over_25ms", "max_ms", "stalled_s"}], "cpu0_stalls_over_10ms",
"cpu0_over_10ms_shared_with_another_cpu"}``: a stall over 25 ms is a deadline miss of any 40 Hz
loop on that CPU, and stalls shared by the CPUs are the whole virtual machine stopping.
"""

from __future__ import annotations

import json


def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=30.0, help="how long to watch (s)")
    parser.add_argument("--priority", type=int, default=50, help="SCHED_FIFO priority of the watch threads")
    parser.add_argument("--json", action="store_true", help="(the output is always JSON)")


def run(args) -> int:
    from hardware.stalls import machine_check

    if not args.seconds > 0:
        raise SystemExit("eed bench stalls: --seconds must be positive")
    print(json.dumps(machine_check(args.seconds, priority=args.priority)))
    return 0
