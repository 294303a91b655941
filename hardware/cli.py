"""``eed hardware emulate|probe|report``: the emulated robot on UDP, and a link check against any robot.

``eed hardware emulate --port PORT [--host 127.0.0.1] [--seed S] [--max-seconds T] [--log PATH] [--stand-in] [--no-realtime] [--cpus LIST]``
serves the replica behind :mod:`hardware.protocol` (see :mod:`hardware.emulator`), as a robot
driver would run: SCHED_FIFO priority 30 on the last CPU where permitted, else nice -10, else
as it is (:func:`hardware.realtime.enter_realtime`; ``--no-realtime`` leaves it alone). It prints
one JSON line ``{"event": "listening", "host", "port", "stand_in", "realtime"}`` when bound and a
JSON report of its counters when it stops.

``eed hardware report LOG`` prints the numbers of a controller-side trial log (steps, control-step
time median / p99, deadline misses, how trials ended).

``eed hardware probe --robot HOST:PORT [--seconds T]`` connects through the safety layer, starts a
trial, sends zero commands for T seconds and prints frame rate, latency and rejection counts.
"""

from __future__ import annotations

import json
import sys
import time


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="action", required=True)
    emu = sub.add_parser("emulate", help="serve the replica as a UDP robot (loopback by default)")
    emu.add_argument("--port", type=int, default=9740, help="UDP port (0: any free port)")
    emu.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    emu.add_argument("--seed", type=int, default=None, help="seed of noise, latency and replica")
    emu.add_argument("--max-seconds", type=float, default=None, help="stop after this long")
    emu.add_argument("--log", default=None, help="write every frame sent to this trial log")
    emu.add_argument("--realtime", action="store_true", default=True,
                     help="(default) SCHED_FIFO priority 30 if permitted, else nice -10, as a robot driver would")
    emu.add_argument("--no-realtime", dest="realtime", action="store_false",
                     help="keep the normal scheduling (and CPU affinity)")
    emu.add_argument("--cpus", default="auto",
                     help="CPUs to pin the emulator to, e.g. '1' or '0,1' (default auto: the last CPU; '' = no pinning)")
    emu.add_argument("--latency", type=float, default=0.0, metavar="MS",
                     help="the servo side's command latency, ms, on top of the link's: the previous command "
                          "acts for the first MS of each period (eed.sim.robot.ReplicaParams.command_latency)")
    emu.add_argument("--stand-in", action="store_true",
                     help="use the labelled stand-in dynamics even if eed.sim exists")
    probe = sub.add_parser("probe", help="check the link to a robot (sends zero commands only)")
    probe.add_argument("--robot", default="127.0.0.1:9740", help="HOST:PORT of the robot")
    probe.add_argument("--seconds", type=float, default=2.0)
    rep = sub.add_parser("report", help="numbers of a trial log: steps, control-step time, deadline misses")
    rep.add_argument("log", help="a .eedlog file written by eed learn --robot (HardwareEnv); its "
                     "LOG.stalls.jsonl, when present, attributes misses to machine stalls")


def run(args) -> int:
    if args.action == "emulate":
        return _emulate(args)
    if args.action == "report":
        from pathlib import Path

        from hardware.log import read_log, summary
        from hardware.stalls import read_stalls

        watch = Path(str(args.log) + ".stalls.jsonl")  # written beside the log by the stall watch
        print(json.dumps(summary(read_log(args.log), stalls=read_stalls(watch) if watch.exists() else None)))
        return 0
    return _probe(args)


def _emulate(args) -> int:
    from hardware.emulator import Emulator, make_replica, serve

    from hardware.realtime import RealtimeParams, enter_realtime, parse_cpus, robot_cpus

    try:
        cpus = robot_cpus() if args.cpus == "auto" else parse_cpus(args.cpus)
    except ValueError as exc:
        print(f"eed hardware emulate: {exc}", file=sys.stderr)
        return 2
    emulator = Emulator(make_replica(stand_in=args.stand_in, command_latency=args.latency), seed=args.seed)
    realtime = (enter_realtime(RealtimeParams().robot_priority, cpus).as_dict() if args.realtime else None)

    def ready(port: int) -> None:
        print(json.dumps({"event": "listening", "host": args.host, "port": port,
                          "stand_in": emulator.stand_in, "realtime": realtime}), flush=True)

    import signal

    from hardware.log import TrialLog

    def on_term(*_):  # a terminated emulator still closes its log and prints its report
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)

    log = TrialLog(args.log, meta={"source": "emulator", "seed": args.seed,
                                   "stand_in": emulator.stand_in}) if args.log else None
    try:
        report = serve(emulator, host=args.host, port=args.port, max_seconds=args.max_seconds,
                       ready=ready, log=log)
    finally:
        if log is not None:
            log.close()
    print(json.dumps({"event": "stopped", **report}), flush=True)
    return 0


def _probe(args) -> int:
    import numpy as np

    from hardware.udp_robot import open_robot

    robot = open_robot(args.robot)
    latencies, n = [], 0
    try:
        robot.start_trial()
        t_end = time.monotonic() + args.seconds
        while time.monotonic() < t_end:
            frame = robot.read()
            latencies.append(time.monotonic() - frame.stamp)  # same host: one monotonic clock
            robot.send(np.zeros(4))
            n += 1
    finally:
        robot.close()
    lat = np.array(latencies) * 1e3
    print(json.dumps({"frames": n, "rate_hz": n / args.seconds,
                      "latency_ms_median": float(np.median(lat)) if n else None,
                      "latency_ms_max": float(lat.max()) if n else None,
                      **robot.report(), **robot.robot.report()}))
    return 0 if n else 1


if __name__ == "__main__":  # python -m hardware.cli emulate ...
    import argparse

    p = argparse.ArgumentParser(prog="hardware")
    add_arguments(p)
    sys.exit(run(p.parse_args()))
