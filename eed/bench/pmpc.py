"""``eed bench pmpc``: cost of the pMPC of Eq. (2) (one value+gradient iteration, one whole plan) for the
energy (D = 9), TDE2 (D = 13) and standard (D = 16) state models, fast (numba) path vs the readable
numpy path, side by side in one run; plus planning cost at N = 1 000 vs 20 000 samples and the refit
time on 19 200 samples (Sec. II, Table II).

The robot data do not exist yet, so the models are fitted to synthetic smooth dynamics
``x' = x + 0.05 tanh(A x + B u + sin(x)) + noise`` with random A, B (seeded). Iteration times are
medians over blocks of 10 calls taken round-robin over the three models and the two paths, so that
all run warm and see the same machine load (the ratios are side by side); wall-clock and CPU (thread)
times are both reported, because a shared machine's load inflates wall-clock medians. ``plan20`` is a
cold-started plan with the tolerances at 0, so that L-BFGS-B runs to 20 evaluations (the target
"a whole 9-D plan with >= 20 evaluations"); ``plan_ms`` is a warm-started plan with the default
options along a synthetic trajectory (as in the 40 Hz loop). ``--profile`` prints instead the time
split of one fast-path evaluation by stage (``eed.bench.pmpc_profile``), for the synthetic models or,
with ``--model-files``, for saved learnt models.
BLAS is pinned to one thread (the process re-executes itself with OPENBLAS_NUM_THREADS=1 if needed):
threaded BLAS slows these small matrices down.
"""

from __future__ import annotations

import argparse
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
    parser.add_argument("--sweep-M", default="25,50,100,150",
                        help="M values for the accuracy-vs-cost sweep on the energy-state data ('' skips it)")
    parser.add_argument("--refit-N", type=int, default=19200, help="samples of the refit timing (480 s at 40 Hz)")
    parser.add_argument("--sample-sizes", default="1000,20000", help="N of the planning-cost-vs-N comparison")
    parser.add_argument("--profile", action="store_true",
                        help="only the time split of one fast-path evaluation by stage (eed.bench.pmpc_profile)")
    parser.add_argument("--model-files", default="",
                        help="with --profile: comma-separated saved TransitionModel .npz files (e.g. a learning "
                             "run's models/ds.npz) profiled from states like the 40 Hz loop's, instead of the "
                             "synthetic models")
    parser.add_argument("--no-reexec", action="store_true", help=argparse.SUPPRESS)


def _synthetic(D: int, U: int, N: int, seed: int, sample_seed: int | None = None):
    """N samples of the synthetic dynamics number ``seed`` (A, B), the trajectory drawn from ``sample_seed``."""
    import numpy as np
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((D, D)) / np.sqrt(D)
    B = rng.standard_normal((D, U))
    if sample_seed is not None:
        rng = np.random.default_rng([seed, sample_seed])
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


def _saved_model_cases(paths, H: int, rng):
    """``(model, loss)`` cases and start states for saved models: ``x ~ N(z_mean, diag z_std^2)`` of the
    model's own training inputs, then ``p(x_1) = f_M(N(x, 0), u)`` as in the ahead scheme (Sec. III-D);
    the loss is one Eq. (21)-like term on the sum of the state (only its own stage depends on it)."""
    import numpy as np
    from eed.model.transition import TransitionModel
    from eed.planner.losses import SaturatingLoss
    cases, starts = [], []
    for path in paths:
        model = TransitionModel.from_dict(dict(np.load(path, allow_pickle=True)))
        D, U = model.D, model.U
        z = model.lgmff.z_mean + model.lgmff.z_std * rng.standard_normal(D + U)
        mu1, S1 = model.step(z[:D], np.zeros((D, D)), z[D:])
        cases.append((model, SaturatingLoss(np.ones(1), np.ones((1, D)), np.zeros((H, 1)))))
        starts.append((mu1, S1, np.tile(z[D:], (H, 1))))
    return cases, starts


def _median(v) -> float:
    import numpy as np
    return float(np.median(v)) if len(v) else float("nan")


def _iteration_timings(cases, H: int, repeats: int, rng, numpy_too: bool = True) -> list[dict]:
    """Median value+gradient times of each (model, loss) in ``cases``: blocks of 10 calls, round-robin
    over the cases and over fast / numpy, so that all of them run warm and see the same machine load
    (robust ratios between them)."""
    import numpy as np
    from eed.planner import fast
    from eed.planner.pmpc import objective_numpy

    block = 10
    paths = [("", None)] + ([("numpy_", objective_numpy)] if numpy_too else [])
    times = [{f"{p}{kind}": [] for p, _ in paths for kind in ("wall", "cpu")} for _ in cases]
    packed = [fast.pack(m.arrays, m.D) for m, _ in cases]
    for _ in range(max(1, repeats // block)):
        for (model, loss), pk, tm in zip(cases, packed, times):
            D, U = model.D, model.U
            S0 = 1e-4 * np.eye(D)
            inputs = [(0.3 * rng.standard_normal(D), rng.uniform(-1, 1, (H, U))) for _ in range(block)]
            for prefix, reference in paths:
                for mu, u in inputs:
                    c, t = time.thread_time(), time.perf_counter()
                    if reference is None:
                        fast.value_and_grad(pk, model.delta, mu, S0, u, loss)
                    else:
                        reference(model.arrays, model.delta, mu, S0, u, loss)
                    tm[f"{prefix}wall"].append(time.perf_counter() - t)
                    tm[f"{prefix}cpu"].append(time.thread_time() - c)
    out = []
    for tm in times:
        row = {"iteration_us": 1e6 * _median(tm["wall"]), "iteration_cpu_us": 1e6 * _median(tm["cpu"])}
        if numpy_too:
            row["numpy_iteration_us"] = 1e6 * _median(tm["numpy_wall"])
            row["numpy_iteration_cpu_us"] = 1e6 * _median(tm["numpy_cpu"])
            row["speedup"] = row["numpy_iteration_us"] / row["iteration_us"]
            row["speedup_cpu"] = row["numpy_iteration_cpu_us"] / row["iteration_cpu_us"]
        out.append(row)
    return out


def _plan_timings(model, loss, H: int, plans: int, rng) -> dict:
    """Plans along a synthetic trajectory: warm-started (as in the 40 Hz loop, default tolerances) and
    cold-started with the tolerances at 0 so that L-BFGS-B runs to 20 evaluations."""
    import numpy as np
    from eed.planner.pmpc import PMPC, PMPCOptions

    D, U = model.D, model.U
    S0 = 1e-4 * np.eye(D)
    lo, hi = -np.ones((H, U)), np.ones((H, U))
    planner = PMPC(model, PMPCOptions(H=H, deadline=1.0))
    forced = PMPC(model, PMPCOptions(H=H, deadline=1.0, max_evaluations=20, pgtol=0.0, ftol=0.0))
    plan_t, plan_n, p20_t, p20_n, p20_c = [], [], [], [], []
    mu = np.zeros(D)
    for _ in range(plans):
        r = planner.plan(mu, S0, loss, lo, hi)
        plan_t.append(r.elapsed)
        plan_n.append(r.evaluations)
        forced.reset()
        c = time.thread_time()
        r20 = forced.plan(mu, S0, loss, lo, hi)
        p20_c.append(time.thread_time() - c)
        p20_t.append(r20.elapsed)
        p20_n.append(r20.evaluations)
        mu, _ = model.step(mu, S0, r.u[0])
        mu = mu + 0.05 * rng.standard_normal(D)
    return {"plan_ms": 1e3 * _median(plan_t), "evaluations": _median(plan_n), "plan20_ms": 1e3 * _median(p20_t),
            "plan20_evaluations": _median(p20_n), "plan20_cpu_ms": 1e3 * _median(p20_c)}


def run(args) -> int:
    if not args.no_reexec and any(os.environ.get(v) != "1" for v in _THREAD_VARS):
        env = dict(os.environ, **{v: "1" for v in _THREAD_VARS})
        argv = [f"--M={args.M}", f"--H={args.H}", f"--N={args.N}", f"--repeats={args.repeats}",
                f"--plans={args.plans}", f"--sweep-M={args.sweep_M}", f"--refit-N={args.refit_N}",
                f"--sample-sizes={args.sample_sizes}", "--no-reexec", f"--model-files={args.model_files}"] + ["--json"] * args.json + ["--quick"] * args.quick \
            + ["--profile"] * args.profile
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
    cases = []
    for name, D in STATES:
        X, Uc, Xn = _synthetic(D, U, args.N, seed=D)
        cases.append((TransitionModel(args.M, seed=0).fit(X, Uc, Xn),
                      _loss(D, H, target=float(np.mean(Xn[:, -4:].sum(1))) + 0.2)))
    if args.profile:
        from eed.bench import pmpc_profile
        starts = None
        if args.model_files:
            cases, starts = _saved_model_cases(args.model_files.split(","), H, rng)
        doc = pmpc_profile.profile(cases, H, rounds=3 if args.quick else 15, starts=starts)
        doc.update(load_average=os.getloadavg()[0], settings={"N": args.N, "M": args.M, "H": H})
        print(json.dumps(doc) if args.json else pmpc_profile.format_profile(doc) + f"\nload average {doc['load_average']:.2f}")
        return 0
    results = []
    for (name, D), (model, loss), it_row in zip(STATES, cases, _iteration_timings(cases, H, args.repeats, rng)):
        row = {"state": name, "D": D, "U": U, "M": args.M, "H": H, **it_row}
        row.update(_plan_timings(model, loss, H, args.plans, rng))
        results.append(row)
        say(json.dumps(row))
    it = {r["state"]: r["iteration_us"] for r in results}
    # planning cost vs number of samples (energy state)
    by_n = {}
    models = {}
    sizes = [int(v) for v in args.sample_sizes.split(",")]
    for N in sizes:
        X, Uc, Xn = _synthetic(9, U, N, seed=9)
        models[N] = TransitionModel(args.M, seed=0).fit(X, Uc, Xn)
    loss = _loss(9, H, target=float(np.mean(Xn[:, -4:].sum(1))) + 0.2)
    it_rows = _iteration_timings([(m, loss) for m in models.values()], H, args.repeats, rng, numpy_too=False)
    for (N, model), it_row in zip(models.items(), it_rows):
        by_n[N] = {**it_row, **_plan_timings(model, loss, H, args.plans, rng)}
    # refit on 19 200 samples x E = 11 (D = 9, U = 2): a fresh model (cold), and a model fitted on the
    # first 14 400 samples refitted on all 19 200 (warm-started hyperparameters, as after each trial)
    X, Uc, Xn = _synthetic(9, U, args.refit_N, seed=1)
    c, t = time.thread_time(), time.perf_counter()
    TransitionModel(args.M, seed=0).fit(X, Uc, Xn)
    fit_cold, fit_cold_cpu = time.perf_counter() - t, time.thread_time() - c
    first = 3 * args.refit_N // 4
    model = TransitionModel(args.M, seed=0).fit(X[:first], Uc[:first], Xn[:first])
    c, t = time.thread_time(), time.perf_counter()
    model.fit(X, Uc, Xn)
    fit_warm, fit_warm_cpu = time.perf_counter() - t, time.thread_time() - c
    # accuracy vs cost: held-out one-step error of the energy-state model and iteration time against M
    sweep = []
    if args.sweep_M:
        X, Uc, Xn = _synthetic(9, U, 6000, seed=9)
        Xt, Ut, Xnt = _synthetic(9, U, 2000, seed=9, sample_seed=1)
        loss = _loss(9, H, target=float(np.mean(Xn[:, -4:].sum(1))) + 0.2)
        for M in (int(v) for v in args.sweep_M.split(",")):
            c = time.thread_time()
            model = TransitionModel(M, seed=0).fit(X, Uc, Xn)
            fit_cpu = time.thread_time() - c
            mean, var = model.predict(Xt, Ut)
            err = (Xnt - mean) / (Xnt - Xt).std(0)
            t = _iteration_timings([(model, loss)], H, max(20, args.repeats // 4), rng, numpy_too=False)[0]
            sweep.append({"M": M, "heldout_nrmse_delta": float(np.sqrt(np.mean(err ** 2))),
                          "heldout_mean_z2": float(np.mean((Xnt - mean) ** 2 / var)),
                          "iteration_cpu_us": t["iteration_cpu_us"], "fit_cpu_s": fit_cpu})
            say(json.dumps(sweep[-1]))
    doc = {
        "results": results,
        "ratio_16_over_9_iteration": it["standard"] / it["energy"],
        "ratio_16_over_9_iteration_cpu": (results[2]["iteration_cpu_us"] / results[0]["iteration_cpu_us"]),
        "samples": {str(N): {k: v for k, v in r.items()} for N, r in by_n.items()},
        f"ratio_N{sizes[-1]}_over_N{sizes[0]}_iteration": by_n[sizes[-1]]["iteration_us"] / by_n[sizes[0]]["iteration_us"],
        f"ratio_N{sizes[-1]}_over_N{sizes[0]}_iteration_cpu":
            by_n[sizes[-1]]["iteration_cpu_us"] / by_n[sizes[0]]["iteration_cpu_us"],
        f"ratio_N{sizes[-1]}_over_N{sizes[0]}_plan20_cpu": by_n[sizes[-1]]["plan20_cpu_ms"] / by_n[sizes[0]]["plan20_cpu_ms"],
        f"ratio_N{sizes[-1]}_over_N{sizes[0]}_plan": by_n[sizes[-1]]["plan_ms"] / by_n[sizes[0]]["plan_ms"],
        "refit_s": {"N": args.refit_N, "cold": fit_cold, "warm": fit_warm, "cold_cpu": fit_cold_cpu, "warm_cpu": fit_warm_cpu},
        "M_sweep": sweep,
        "load_average": os.getloadavg()[0],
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
