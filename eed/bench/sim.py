"""``eed bench sim``: control steps per second of the MuJoCo replica (issue 3, target >= 1000/s).

One control step = the one clamp + 25 physics steps of 1 ms in one ``mj_step`` call + ``mj_forward``
+ the :class:`eed.observation.SensorFrame` (observation included), i.e. exactly
:meth:`eed.sim.env.WalkerEnv.step`. Variants run side by side in one process, so their ratios are
meaningful on a noisy machine: flat, 0-10 mm and 0-15 mm terrain (Sec. V-A3), each with zero commands
("stand") and a 1 Hz squat of both legs ("squat", contacts loaded and moving), plus the bare physics
of the same squat without observations ("physics only"). Resets are not timed. Wall-clock rates
(the target) and process-CPU rates (less sensitive to other load on the machine) are both printed.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np


def add_arguments(parser) -> None:
    parser.add_argument("--steps", type=int, default=2000, help="timed control steps per variant")
    parser.add_argument("--repeats", type=int, default=5, help="best of this many interleaved rounds")
    parser.add_argument("--json", action="store_true", help="print JSON only")


def _squat(n: int, robot) -> np.ndarray:
    from eed.kinematics import local_rates_from_task
    t = np.arange(n) * robot.dt
    a, b = local_rates_from_task(0.6 * np.sin(2 * np.pi * t), 0.0)
    return np.stack([a, b, a, b], axis=1)


def _time_once(env, commands, seed: int, physics_only: bool) -> tuple[float, float]:
    """(wall, process CPU) seconds for ``commands`` after a reset (the reset is not timed)."""
    import mujoco
    env.reset(seed)
    m, d, n = env.model, env.data, env.n_substeps
    t0, c0 = time.perf_counter(), time.process_time()
    if physics_only:
        for u in commands:
            d.ctrl[:] = u
            mujoco.mj_step(m, d, nstep=n)
    else:
        for u in commands:
            env.step(u)
    return time.perf_counter() - t0, time.process_time() - c0


def run(args) -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from eed.sim.env import WalkerEnv
    from eed.sim.terrain import FLAT, ROUGH_10MM, ROUGH_15MM

    cases = []
    for tname, terrain in (("flat", FLAT), ("rough_10mm", ROUGH_10MM), ("rough_15mm", ROUGH_15MM)):
        env = WalkerEnv(terrain=terrain)
        squat = _squat(args.steps, env.robot)
        for vname, cmds, phys in (("stand", np.zeros((args.steps, 4)), False), ("squat", squat, False),
                                  ("squat physics only", squat, True)):
            cases.append((tname, vname, env, cmds, phys))
    best = [float("inf")] * len(cases)
    best_cpu = [float("inf")] * len(cases)
    for r in range(args.repeats):          # interleaved rounds: machine load hits all variants alike
        for i, (_, _, env, cmds, phys) in enumerate(cases):
            wall, cpu = _time_once(env, cmds, r, phys)
            best[i], best_cpu[i] = min(best[i], wall), min(best_cpu[i], cpu)
    results = []
    for (tname, vname, env, cmds, _), t, c in zip(cases, best, best_cpu):
        sps = len(cmds) / t
        results.append({"terrain": tname, "variant": vname, "control_steps_per_s": round(sps, 1),
                        "real_time_factor": round(sps * env.robot.dt, 2),
                        "control_steps_per_cpu_s": round(len(cmds) / max(c, 1e-9), 1),
                        "steps": len(cmds)})
    ref = next(r for r in results if r["terrain"] == "flat" and r["variant"] == "squat")
    for r in results:
        r["ratio_to_flat_squat"] = round(r["control_steps_per_s"] / ref["control_steps_per_s"], 3)
    out = {"benchmark": "sim", "target_control_steps_per_s": 1000, "results": results,
           "load_average_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count(),
           "meets_target": all(r["control_steps_per_s"] >= 1000 for r in results)}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"{'terrain':<12} {'variant':<20} {'steps/s':>9} {'x real time':>11} {'ratio':>6} "
              f"{'steps/cpu-s':>11}")
        for r in results:
            print(f"{r['terrain']:<12} {r['variant']:<20} {r['control_steps_per_s']:9.0f} "
                  f"{r['real_time_factor']:11.1f} {r['ratio_to_flat_squat']:6.2f} "
                  f"{r['control_steps_per_cpu_s']:11.0f}")
        print(f"load average {out['load_average_1min']} on {out['cpus']} CPUs; target >= 1000 steps/s: "
              f"{'met' if out['meets_target'] else 'NOT met'}")
    return 0
