"""How long after a command the swing leg answers it: the loop's effective delay (deviation L21).

With a command latency d the command issued at frame t acts from t + d (:mod:`eed.sim.latency`),
and the velocity servo then follows its setpoint with a lag of its own (deviations.md R7). Between two
frames the swing leg's angle therefore moves with both the command in flight u_{t-1} and the new
one u_t::

    Delta phi_swg(t -> t+1) ~ a u_{t-1} + b u_t    (the same for psi_swg)

and ``d_eff = T a / (a + b)`` (``T`` the period) is, in effect, when the new command's motion starts:
the command latency plus the servo's lag. This study draws every control uniformly from the
state-aware box (the first trial of interpretation L4, so u_{t-1} and u_t are independent), with no
model, on flat ground, and fits ``a``, ``b`` by least squares over the SS samples.

:func:`window_fit` asks the question of deviation L22 on the same trials: cut at a lead L after
each frame (``x(t + L) -> x(t + 1 + L)``, linear between frames, as L18 does at L = d), how much of
the swing leg's increment is still the previous command's, and how much does u_t alone explain?

``python -m eed.studies.servo_lag --latency 0,15 --samples 60 [--windows 0,15,22,25]`` prints one JSON
line per latency (and per window lead).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from eed.learning.config import LearnConfig
from eed.states import STATE_FORMULATIONS


def samples_at(latency_ms: float, samples_s: float, seed: int = 0):
    """SS transitions ``(X, U = [u_{t-1}, u_t], X_next)`` of exploring trials (no model) at a latency."""
    return exploring_trials(latency_ms, samples_s, seed)[0]


def exploring_trials(latency_ms: float, samples_s: float, seed: int = 0):
    """``(SS transitions as in samples_at, [trial logs])`` of exploring trials (no model) at a latency."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.mbrl import F_CONTROL, make_env
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.learning.trial import run_trial
    from eed.options import controls

    cfg = LearnConfig(command_latency=latency_ms, transitions="in-flight", seed=seed, max_trial_s=30.0)
    env = make_env(cfg)
    agent = WalkingAgent(cfg, {}, explore=True, controls=controls(cfg))
    trial, logs = 0, []
    while len(agent.dataset) < samples_s * F_CONTROL:
        s = trial_seed(cfg, trial)
        logs.append(run_trial(env, agent, trial=trial, seed=s, target_distance=cfg.target_distance,
                              max_steps=round(cfg.max_trial_s * F_CONTROL), reset_kwargs=reset_kwargs(cfg, s)).log)
        trial += 1
    return agent.dataset.ss.arrays(include_crossed=False), logs


def window_fit(logs: list[dict], lead_ms: float, robot=None) -> dict:
    """Deviation L22's question at one window lead (module docstring): over the SS steps whose step,
    previous and next step are SS on the same support leg, the increments of phi_swg and psi_swg
    from ``x(t + L)`` to ``x(t + 1 + L)``, fitted on u_t alone and on ``[u_{t-1}, u_t]``."""
    from eed.learning.timing import interpolate
    from eed.observation import frame_from_vector
    from eed.params import RobotParams
    from eed.states import measure

    robot = robot or RobotParams()
    layout = STATE_FORMULATIONS["eed"]
    names = layout.names()
    f = min(lead_ms * 1e-3 / robot.dt, 1.0)
    rows, y = [], []
    for log in logs:
        frames = [frame_from_vector(v) for v in log["frame"]]
        phase, support, u = np.asarray(log["phase"]), np.asarray(log["support"]), np.asarray(log["u"])
        for t in range(1, len(frames) - 2):
            if not (np.all(phase[t - 1:t + 2] == 1) and np.all(support[t - 1:t + 2] == support[t])):
                continue

            def x(a, b):
                return layout.from_measurements(measure(interpolate(a, b, f), int(support[t]), robot)).to_vector()

            y.append(x(frames[t + 1], frames[t + 2]) - x(frames[t], frames[t + 1]))
            rows.append((u[t - 1], u[t]))
    y = np.array(y)
    prev, now = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
    out = {"lead_ms": lead_ms, "steps": len(y)}
    for j, name in enumerate(("phi_swg", "psi_swg")):
        target = y[:, names.index(name)]
        one = np.column_stack([now[:, j], np.ones(len(target))])
        two = np.column_stack([prev[:, j], now[:, j], np.ones(len(target))])
        c1, *_ = np.linalg.lstsq(one, target, rcond=None)
        c2, *_ = np.linalg.lstsq(two, target, rcond=None)

        def r2(A, c):
            return round(1.0 - float(np.var(target - A @ c) / np.var(target)), 3)

        out[name] = {"R2_u_t": r2(one, c1), "R2_both": r2(two, c2), "coef_previous": round(float(c2[0]), 5),
                     "coef_u_t": round(float(c2[1]), 5)}
    return out


def effective_delay(X, U, X_next, period: float) -> dict:
    """Least-squares ``a``, ``b`` of phi_swg and psi_swg (module docstring), R^2, and ``d_eff`` (ms)."""
    names = STATE_FORMULATIONS["eed"].names()
    out = {}
    for j, name in enumerate(("phi_swg", "psi_swg")):
        i = names.index(name)
        y = X_next[:, i] - X[:, i]
        A = np.column_stack([U[:, j], U[:, 2 + j], np.ones(len(y))])
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        a, b = float(coef[0]), float(coef[1])
        r2 = 1.0 - float(np.var(y - A @ coef) / np.var(y))
        out[name] = {"a_in_flight": round(a, 5), "b_new": round(b, 5), "R2": round(r2, 3),
                     "d_eff_ms": round(1e3 * period * a / (a + b), 1)}
    return out


def main(argv=None) -> int:
    from eed.params import RobotParams

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--latency", default="0,15", help="comma-separated command latencies, ms")
    p.add_argument("--samples", type=float, default=60.0, help="s of samples per latency")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--windows", default="", help="comma-separated window leads L, ms (window_fit)")
    args = p.parse_args(argv)
    for d in (float(v) for v in args.latency.split(",")):
        (X, U, Xn), logs = exploring_trials(d, args.samples, args.seed)
        print(json.dumps({"latency_ms": d, "ss_samples": len(X),
                          **effective_delay(X, U, Xn, RobotParams().dt)}), flush=True)
        for lead in (float(v) for v in args.windows.split(",") if v):
            print(json.dumps({"latency_ms": d, **window_fit(logs, lead)}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
