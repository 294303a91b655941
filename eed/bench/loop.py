"""``eed bench loop``: the real-time control step of the hardware loop (Sec. III-D, IV-A1), timed.

One control step is what the controller computes in each 25 ms period (40 Hz) on a robot::

    sensor read (wire decode + sequence guard) -> energy state (eed.states.measure, Eq. 16-18)
    -> ahead pMPC (Eq. 1, 2: predict x_{t+1}, plan u_{t+1}) -> controller + clamp -> safety layer
    -> command (wire encode) -> transition record (agent.observe) -> trial log

It runs the real code path: :class:`eed.learning.agent.WalkingAgent` on
:class:`hardware.learning.HardwareEnv` over :class:`hardware.safety.SafeRobot` over an in-process
emulated robot (:class:`hardware.local.InProcessRobot`: the MuJoCo replica behind the wire format,
with sensor noise and 14-bit encoders), with models fitted on an exploration warm-up so that the
pMPC really plans. Time spent on the robot's side (replica step, sensor model, frame encoding) is
measured and left out; steps are run back to back, not at wall-clock 40 Hz. A step longer than
1/f = 25 ms (wall clock) is a deadline miss (the in-process form of the definition in
:mod:`hardware.safety`: there is no link, so a frame "arrives" when it is read); ``cpu_ms`` gives
the same steps in CPU time of the controller's thread, which other processes do not inflate (the
hypervisor's steal still does, see :class:`hardware.realtime.StealClock`).

``--realtime`` runs the timed loop as ``eed learn --robot`` does (SCHED_FIFO 20 on CPU 0, falling
back to nice -10); trials run without automatic garbage collection (:class:`hardware.realtime.TrialGC`).
``--send-before-plan`` sends each command through ``HardwareEnv.send_now`` before the ahead plan
is computed (the order of Sec. III-D: the control of period t is known before the plan for t + 1
starts), through ``WalkingAgent.on_command``, as ``eed learn --robot`` does. Then ``median_ms``/``p99_ms`` are frame read -> command sent, and a miss is a command later than
1/f or a whole cycle longer than 1/f (the next frame would wait for it). Output (JSON)::

    {"median_ms", "p99_ms", "max_ms", "deadline_misses", "steps", "stages": [...],
     "stage_ms": {"act": (energy state + ahead pMPC + controller), "plan": (the ahead pMPC inside act),
     "hardware_io": (safety, wire encode/decode, log), "observe": (transition record), "cycle": (all
     of it)}, "order", "realtime", "planned_steps", "plan_ms_median", ...}

BLAS is pinned to one thread (the process re-executes itself if needed): small matrices.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

STAGES = [
    "sensor_read: hardware.protocol.decode + SequenceGuard",
    "energy_state: eed.states.measure (Eq. 16-18)",
    "ahead_pmpc: eed.planner.pmpc (Eq. 1, 2) when the phase has a model",
    "controller + clamp: eed.gait.controller, eed.actuation.clamp_actuator_velocities",
    "safety: hardware.safety.SafeRobot (joint limits, e-stop, deadline)",
    "command: hardware.protocol.encode_command",
    "record: WalkingAgent.observe (transition into the dataset)",
    "log: hardware.log.TrialLog (sensor, command, timing records)",
]


def add_arguments(parser) -> None:
    parser.add_argument("--steps", type=int, default=10_000, help="timed control steps")
    parser.add_argument("--warm-samples", type=float, default=20.0,
                        help="seconds of exploration samples the models are fitted on before timing")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-log", action="store_true", help="leave the trial log out of the step")
    parser.add_argument("--json", action="store_true", help="print only the JSON document")
    parser.add_argument("--no-reexec", action="store_true", help="do not re-run with BLAS on one thread")
    parser.add_argument("--realtime", action="store_true",
                        help="SCHED_FIFO 20 on CPU 0 if permitted (else nice -10), as eed learn --robot runs")
    parser.add_argument("--send-before-plan", action="store_true",
                        help="send each command before the ahead plan is computed (the order Sec. III-D "
                             "implies, as eed learn --robot does)")


def _percentile(values, q: float) -> float:
    import numpy as np
    return float(np.percentile(np.asarray(values), q)) if len(values) else float("nan")


class PlanTimer:
    """Times the ahead pMPC apart from the rest of ``act`` (it wraps the agent's ahead planner's
    ``start``, an instance attribute only) and, with ``send_first``, sends each command through
    ``env.send_now`` as soon as the agent has it (``agent.on_command``), before the plan starts."""

    def __init__(self, agent, env, send_first: bool) -> None:
        self.plan_s = 0.0
        self.sent_at: float | None = None
        ahead, start = agent.ahead, agent.ahead.start

        def timed_start(job):
            t = time.perf_counter()
            try:
                return start(job)
            finally:
                self.plan_s += time.perf_counter() - t

        def send(command):
            env.send_now(command)
            self.sent_at = time.perf_counter()

        ahead.start = timed_start
        agent.on_command = send if send_first else None

    def begin_step(self) -> None:
        self.plan_s, self.sent_at = 0.0, None


def _episodes(env, agent, steps: int, seed0: int, on_step=None, timer: PlanTimer | None = None):
    """Run trials back to back for ``steps`` control steps; ``on_step`` gets per-step seconds:
    ``step`` (frame read -> command sent, the control-step latency without link delays), ``cpu``,
    ``act``, ``plan`` (ahead pMPC inside act), ``hardware_io``, ``observe``, ``cycle`` (the whole
    step, plan and record included, robot side excluded)."""
    from eed.learning.trial import termination

    robot_side = env.robot.robot  # the InProcessRobot under the safety layer
    done, trial = 0, 0
    while done < steps:
        frame = env.reset(seed=seed0 + trial)
        agent.begin_trial(frame, trial)
        for _ in range(600):
            if timer is not None:
                timer.begin_step()
            before, cpu_before = robot_side.robot_side_s, robot_side.robot_side_cpu_s
            c0 = time.thread_time()
            t0 = time.perf_counter()
            command = agent.act(frame)
            t1 = time.perf_counter()
            robot_in_act = robot_side.robot_side_s - before  # a command sent early, inside act
            nxt = env.step(command)
            t2 = time.perf_counter()
            record = agent.observe(nxt)
            t3 = time.perf_counter()
            cpu = time.thread_time() - c0 - (robot_side.robot_side_cpu_s - cpu_before)
            robot_s = robot_side.robot_side_s - before
            io = t2 - t1 - (robot_s - robot_in_act)
            sent_early = timer is not None and timer.sent_at is not None
            cycle = t3 - t0 - robot_s
            # sent early: frame read -> command handed to the link (its delivery into the
            # in-process robot is the robot's side); otherwise the whole cycle, as always
            step_s = timer.sent_at - t0 - robot_in_act if sent_early else cycle
            P_z, P_x_dot = agent.com_from_support(nxt)
            if on_step is not None:
                on_step({"step": step_s, "cpu": cpu,
                         "act": t1 - t0 - robot_in_act, "plan": timer.plan_s if timer is not None else float("nan"),
                         "hardware_io": io, "observe": t3 - t2, "cycle": cycle}, record)
            done += 1
            frame = nxt
            if done >= steps or env.trial_end or termination(env.distance, P_z, P_x_dot, 8.23):
                break
        trial += 1
    return trial


def run(args) -> int:
    if not args.no_reexec and any(os.environ.get(v) != "1" for v in _THREAD_VARS):
        env = dict(os.environ, **{v: "1" for v in _THREAD_VARS})
        argv = ([f"--steps={args.steps}", f"--warm-samples={args.warm_samples}", f"--seed={args.seed}",
                 "--no-reexec"] + ["--json"] * args.json + ["--no-log"] * args.no_log
                + ["--realtime"] * args.realtime + ["--send-before-plan"] * args.send_before_plan)
        sys.stdout.flush()
        os.execve(sys.executable, [sys.executable, "-m", "eed.bench.loop", *argv], env)
    import numpy as np

    from eed.learning.agent import WalkingAgent
    from eed.learning.config import LearnConfig
    from eed.learning.mbrl import fit_models
    from hardware.emulator import Emulator, SimReplica
    from hardware.learning import HardwareEnv
    from hardware.local import InProcessRobot
    from hardware.log import TrialLog
    from hardware.safety import SafeRobot

    if args.steps < 1:
        print("eed bench loop: --steps must be >= 1", file=sys.stderr)
        return 2
    config = LearnConfig(seed=args.seed, target_distance=8.23)
    realtime = None
    if args.realtime:
        from hardware.realtime import RealtimeParams, controller_cpus, enter_realtime
        realtime = enter_realtime(RealtimeParams().controller_priority, controller_cpus(),
                                  log=None if args.json else print).as_dict()
    tmp = tempfile.TemporaryDirectory(prefix="eed-bench-loop-")
    log = None if args.no_log else TrialLog(os.path.join(tmp.name, "bench.eedlog"), meta={"bench": "loop"})
    from hardware.realtime import TrialGC
    env = HardwareEnv(SafeRobot(InProcessRobot(Emulator(SimReplica(), seed=args.seed))), log=log,
                      trial_gc=TrialGC())  # no collection inside a trial, as robot_env runs

    # warm-up: explore, then fit the DS and SS models so that the timed steps plan ahead
    t_warm = time.perf_counter()
    agent = WalkingAgent(config)
    timer = PlanTimer(agent, env, send_first=args.send_before_plan)
    _episodes(env, agent, int(round(args.warm_samples * agent.robot.f_control)), seed0=10_000, timer=timer)
    warm_steps = len(agent.dataset)
    models = fit_models(agent.dataset, config)
    agent.set_models(models)
    try:  # compile the planner's fast path now, not inside the first timed step
        from eed.planner import fast
        fast.warm_up()
    except ImportError:
        pass
    _episodes(env, agent, 80, seed0=20_000, timer=timer)  # untimed: first plans, caches
    warm_s = time.perf_counter() - t_warm

    step_s: list[float] = []
    cpu_s: list[float] = []
    parts: dict[str, list[float]] = {"act": [], "plan": [], "hardware_io": [], "observe": [], "cycle": []}
    plan_ms: list[float] = []
    sources = {0: 0, 1: 0, 2: 0}

    def on_step(t, record):
        step_s.append(t["step"])
        cpu_s.append(t["cpu"])
        for k in parts:
            parts[k].append(t[k])
        sources[int(record.get("source", 1))] = sources.get(int(record.get("source", 1)), 0) + 1
        if np.isfinite(record.get("plan_ms", np.nan)):
            plan_ms.append(float(record["plan_ms"]))

    misses_before = env.robot.deadline_misses
    load_before = os.getloadavg()[0]
    t_run = time.perf_counter()
    trials = _episodes(env, agent, args.steps, seed0=0, on_step=on_step, timer=timer)
    run_s = time.perf_counter() - t_run
    env.close()
    ms = np.asarray(step_s) * 1e3
    cycle_ms = np.asarray(parts["cycle"]) * 1e3
    deadline_ms = 1e3 * env.robot.safety.deadline
    # a miss: the command later than 1/f after its frame; with the command sent before the plan, also
    # a cycle longer than 1/f (the next frame would then wait for the controller: hardware.safety)
    late = (ms > deadline_ms) | ((cycle_ms > deadline_ms) if args.send_before_plan else False)
    doc = {
        "median_ms": round(float(np.median(ms)), 4),
        "p99_ms": round(_percentile(ms, 99), 4),
        "max_ms": round(float(ms.max()), 4),
        "deadline_misses": int(np.sum(late)),
        "steps": int(ms.size),
        "deadline_ms": deadline_ms,
        "stages": STAGES if log is not None else STAGES[:-1],
        "cpu_ms": {"median": round(1e3 * float(np.median(cpu_s)), 4), "p99": round(1e3 * _percentile(cpu_s, 99), 4),
                   "over_deadline": int(np.sum(np.asarray(cpu_s) * 1e3 > deadline_ms)),
                   "note": "CPU time of the controller thread (whole cycle): what the step costs, without "
                           "the waiting for a CPU that other processes add; hypervisor steal still counts "
                           "in it (hardware.realtime.StealClock)"},
        "order": ("command sent before the ahead plan (--send-before-plan): median/p99 are frame read -> "
                  "command sent; misses also count cycles > 1/f" if args.send_before_plan else
                  "command returned by act after the ahead plan (eed.learning today): median/p99 are the "
                  "whole cycle"),
        "realtime": realtime,
        "stage_ms": {k: {"median": round(1e3 * float(np.median(v)), 4),
                         "p99": round(1e3 * _percentile(v, 99), 4)} for k, v in parts.items()},
        "planned_steps": len(plan_ms),
        "plan_ms_median": round(float(np.median(plan_ms)), 4) if plan_ms else None,
        "plan_ms_p99": round(_percentile(plan_ms, 99), 4) if plan_ms else None,
        "controls": {"plan": sources.get(0, 0), "u*": sources.get(1, 0), "explore": sources.get(2, 0)},
        "models": sorted(models),
        "warm_samples_s": warm_steps / agent.robot.f_control,
        "trials": trials,
        "safety_deadline_misses": env.robot.deadline_misses - misses_before,
        "robot": "in-process emulator: eed.sim replica behind hardware.protocol, noise, 14-bit encoders",
        "timing": "robot side excluded; steps back to back (not paced at 40 Hz)",
        "wall_s": {"warm_up_and_fit": round(warm_s, 2), "timed_run": round(run_s, 2)},
        "threads": {v: os.environ.get(v) for v in _THREAD_VARS},
        "load_avg_1min": {"before": round(load_before, 2), "after": round(os.getloadavg()[0], 2),
                          "cpus": os.cpu_count()},
    }
    tmp.cleanup()
    if args.json:
        print(json.dumps(doc))
    else:
        print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(prog="eed bench loop")
    add_arguments(parser)
    sys.exit(run(parser.parse_args()))
