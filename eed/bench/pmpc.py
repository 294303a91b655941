"""``eed bench pmpc``: cost of the pMPC of Eq. (2) (one value+gradient iteration, one whole plan) for the
energy (D = 9), TDE2 (D = 13) and standard (D = 16) state models, fast (numba) path vs the readable
numpy path, side by side in one run; plus planning cost at N = 1 000 vs 20 000 samples and the refit
time on 19 200 samples (Sec. II, Table II).

The robot data do not exist yet, so the models are fitted to synthetic smooth dynamics
``x' = x + 0.05 tanh(A x + B u + sin(x)) + noise`` with random A, B (seeded). Timings are medians over
interleaved repetitions (fast, numpy, fast, numpy, ...), so both paths see the same machine load.
BLAS is pinned to one thread (the process re-executes itself with OPENBLAS_NUM_THREADS=1 if needed):
threaded BLAS slows these small matrices down.
"""

from __future__ import annotations

import json
import os
import sys
import time

STATES = (("energy", 9), ("tde2", 13), ("standard", 16))
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def add_arguments(parser) -> None:
    parser.add_argument("--json", action="store_true", help="print only the JSON document")
    parser.add_argument("--M", type=int, default=100, help="number of random frequencies (2M features)")
    parser.add_argument("--H", type=int, default=3, help="horizon (Sec. III-D: 3)")
    parser.add_argument("--N", type=int, default=2000, help="training samples of the per-state models")
    parser.add_argument("--repeats", type=int, default=200, help="interleaved timing repetitions")
    parser.add_argument("--plans", type=int, default=60, help="plans along a synthetic trajectory")
    parser.add_argument("--quick", action="store_true", help="few repetitions (a smoke run)")
    parser.add_argument("--no-reexec", action="store_true", help=argparse_suppress())


def argparse_suppress():
    import argparse
    return argparse.SUPPRESS


def _synthetic(D: int, U: int, N: int, seed: int):
    import numpy as np
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((D, D)) / np.sqrt(D)
    B = rng.standard_normal((D, U))
    X = np.empty((N, D))
    Uc = rng.uniform(-1.0, 1.0, (N, U))
    x = np.zeros(D)
    for n in range(N):                      # a wandering trajectory, like logged robot samples
        X[n] = x
        x = 0.98 * x + 0.05 * np.tanh(A @ x + B @ Uc[n] + np.sin(x)) + 0.05 * rng.standard_normal(D)
    X_next = X + 0.05 * np.tanh(X @ A.T + Uc @ B.T + np.sin(X)) + 0.003 * rng.standard_normal((N, D))
    return X, Uc, X_next


def _loss(D: int, H: int, target: float):
    import numpy as np
    from eed.planner.losses import SaturatingLoss
    C = np.zeros((1, D))
    C[0, -4:] = 1.0                           # Eq. (21): ones on the (synthetic) energy entries
    return SaturatingLoss(np.ones(1), C, np.full((H, 1), target))


def _timings(model, loss, H: int, repeats: int, plans: int, rng, numpy_too: bool = True):
    """Interleaved median iteration times (fast, numpy) and plan statistics along a trajectory."""
    import numpy as np
    from eed.planner import fast
    from eed.planner.pmpc import PMPC, PMPCOptions, objective_numpy

    D, U = model.D, model.U
    a = model.arrays
    packed = fast.pack(a, D)
    S0 = 1e-4 * np.eye(D)
    t_fast, t_numpy = [], []
    for _ in range(repeats):
        mu = 0.3 * rng.standard_normal(D)
        u = rng.uniform(-1, 1, (H, U))
        t = time.perf_counter()
        fast.value_and_grad(packed, model.delta, mu, S0, u, loss)
        t_fast.append(time.perf_counter() - t)
        if numpy_too:
            t = time.perf_counter()
            objective_numpy(a, model.delta, mu, S0, u, loss)
            t_numpy.append(time.perf_counter() - t)
    lo, hi = -np.ones((H, U)), np.ones((H, U))
    planner = PMPC(model, PMPCOptions(H=H, deadline=1.0))
    forced = PMPC(model, PMPCOptions(H=H, deadline=1.0, max_evaluations=20, pgtol=0.0))
    plan_t, plan_n, p20_t, p20_n = [], [], [], []
    mu = np.zeros(D)
    for _ in range(plans):
        r = planner.plan(mu, S0, loss, lo, hi)      # warm-started, as in the 40 Hz loop
        plan_t.append(r.elapsed)
        plan_n.append(r.evaluations)
        forced.reset()
        r20 = forced.plan(mu, S0, loss, lo, hi)      # cold start, run to 20 evaluations
        p20_t.append(r20.elapsed)
        p20_n.append(r20.evaluations)
        mu, _ = model.step(mu, S0, r.u[0])
        mu = mu + 0.05 * rng.standard_normal(D)
    med = lambda v: float(np.median(v))
    out = {"iteration_us": 1e6 * med(t_fast), "plan_ms": 1e3 * med(plan_t), "evaluations": med(plan_n),
           "plan20_ms": 1e3 * med(p20_t), "plan20_evaluations": med(p20_n)}
    if numpy_too:
        out["numpy_iteration_us"] = 1e6 * med(t_numpy)
        out["speedup"] = out["numpy_iteration_us"] / out["iteration_us"]
    return out


def run(args) -> int:
    if not args.no_reexec and any(os.environ.get(v) != "1" for v in _THREAD_VARS):
        env = dict(os.environ, **{v: "1" for v in _THREAD_VARS})
        argv = [f"--M={args.M}", f"--H={args.H}", f"--N={args.N}", f"--repeats={args.repeats}",
                f"--plans={args.plans}", "--no-reexec"] + ["--json"] * args.json + ["--quick"] * args.quick
        sys.stdout.flush()
        os.execve(sys.executable, [sys.executable, "-m", "eed.bench.pmpc", *argv], env)
    import numpy as np
    from eed.model.transition import TransitionModel
    from eed.planner import fast

    if args.quick:
        args.repeats, args.plans = 20, 5
    say = (lambda *a: None) if args.json else (lambda *a: print(*a, file=sys.stderr))
    t = time.perf_counter()
    fast.warm_up()
    say(f"numba warm-up {time.perf_counter() - t:.1f} s")
    rng = np.random.default_rng(0)
    U, H = 2, args.H
    results = []
    for name, D in STATES:
        X, Uc, Xn = _synthetic(D, U, args.N, seed=D)
        model = TransitionModel(args.M, seed=0).fit(X, Uc, Xn)
        loss = _loss(D, H, target=float(np.mean(Xn[:, -4:].sum(1))) + 0.2)
        row = {"state": name, "D": D, "U": U, "M": args.M, "H": H}
        row.update(_timings(model, loss, H, args.repeats, args.plans, rng))
        results.append(row)
        say(json.dumps(row))
    it = {r["state"]: r["iteration_us"] for r in results}
    # planning cost vs number of samples (energy state)
    by_n = {}
    models = {}
    for N in (1000, 20000):
        X, Uc, Xn = _synthetic(9, U, N, seed=9)
        models[N] = TransitionModel(args.M, seed=0).fit(X, Uc, Xn)
    loss = _loss(9, H, target=float(np.mean(Xn[:, -4:].sum(1))) + 0.2)
    for N, model in models.items():
        by_n[N] = _timings(model, loss, H, args.repeats, args.plans, rng, numpy_too=False)
    # refit on 19 200 samples x E = 11 (D = 9, U = 2), cold and warm-started (as after each trial)
    X, Uc, Xn = _synthetic(9, U, 19200, seed=1)
    model = TransitionModel(args.M, seed=0)
    t = time.perf_counter()
    model.fit(X, Uc, Xn)
    fit_cold = time.perf_counter() - t
    X2, U2, Xn2 = _synthetic(9, U, 19200, seed=2)
    t = time.perf_counter()
    model.fit(X2, U2, Xn2)
    fit_warm = time.perf_counter() - t
    doc = {
        "results": results,
        "ratio_16_over_9_iteration": it["standard"] / it["energy"],
        "samples": {str(N): {k: v for k, v in r.items()} for N, r in by_n.items()},
        "ratio_N20000_over_N1000_iteration": by_n[20000]["iteration_us"] / by_n[1000]["iteration_us"],
        "ratio_N20000_over_N1000_plan": by_n[20000]["plan_ms"] / by_n[1000]["plan_ms"],
        "refit_19200_s": {"cold": fit_cold, "warm": fit_warm},
        "settings": {"N": args.N, "repeats": args.repeats, "plans": args.plans,
                     "threads": {v: os.environ.get(v) for v in _THREAD_VARS}},
    }
    print(json.dumps(doc, indent=None if args.json else 2))
    return 0


if __name__ == "__main__":
    import argparse
    parser = argparse.ArgumentParser(prog="eed bench pmpc")
    add_arguments(parser)
    sys.exit(run(parser.parse_args()))
