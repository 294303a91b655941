"""Where the time of one value+gradient evaluation of the pMPC objective (Eq. 2 through Eq. 1) goes, in
the compiled path ``eed.planner.fast``: ``eed bench pmpc --profile``.

Each stage of one moment-matching step and of its adjoint is timed on its own, on the real intermediates
of an H-step evaluation (those of the last step, k = H), by calling the kernel's own stage functions
``R`` times in a compiled loop (no Python in between); Per evaluation a stage runs H times. The
whole kernel is timed the same way and from Python (the difference is the per-call Python and
dispatch overhead); what the stages do not cover (small D x D loops, allocations) is the remainder.
Stages are grouped by how their cost scales: ``M^2 D`` (BLAS products of an (M, M) matrix), ``M^2``
(the elementwise pair passes), ``M D`` / ``D^2`` (the rest). Rounds are taken round-robin over the
models, so that all see the same machine load; the median and the minimum over rounds are reported.

``layouts`` times the (M, M) x (M, D) products in the orientations the previous version used against
the current ones, for D = 8..17: OpenBLAS is faster on multiples of 8 columns, which is why the
13-D model was no faster than the 16-D one.
"""

from __future__ import annotations

import time

import numba
import numpy as np


@numba.njit
def _repeat(R, f, *args):
    for _ in range(R):
        f(*args)


@numba.njit(cache=True)
def _dot(a, b, out):
    np.dot(a, b, out)


@numba.njit(cache=True)
def _dot_alloc(a, b):
    np.dot(a, b)


def _stages(fast, pk, delta, mx, Sx, u, loss, sl, k):
    """``{name: (group, calls per step, function, args)}`` for step k's intermediates ``sl``."""
    Ap, Am, Z, P = sl["Ap_"][k].copy(), sl["Am_"][k].copy(), sl["Z_"][k].copy(), np.empty_like(sl["P"])
    TT, alT, beT, GmT = sl["TT_"][k].copy(), sl["alT_"][k].copy(), sl["beT_"][k].copy(), sl["GmT_"][k].copy()
    ApalT, AmbeT = sl["ApalT_"][k].copy(), sl["AmbeT_"][k].copy()
    kap, c, s, gc, gs = (sl[n][k].copy() for n in ("kap_", "c_", "s_", "gc_", "gs_"))
    M, D = pk.Ox.shape
    q, d = np.empty(M), np.empty(M)
    fast._phases(pk.OxT, pk.OuT, pk.b, TT, mx, u, q, d, np.empty(M), np.empty(M), np.empty(M))
    dmax = float(d.max())
    np.dot(TT.T, pk.OxT, P)
    g_S = np.eye(D) * 1e-3 + 1e-4                    # a symmetric adjoint of the right size
    XT, gAlT, gBeT, gGmT, gTT = g_S @ alT, g_S @ ApalT, g_S @ AmbeT, 2.0 * g_S @ TT, np.empty((D, M))
    g_P, g_Am = alT.T @ g_S @ alT, beT.T @ g_S @ beT
    g_c, g_s, g_kap, g_d = np.zeros(M), np.zeros(M), np.empty(M), np.empty(M)
    m0 = alT @ kap
    dd, mm = np.empty((D, D)), np.empty((D, D))
    return {
        # forward
        "T^T = S_x Omega_x^T [D,D x D,M]": ("D^2 M", 1, _dot, (Sx, pk.OxT, TT)),
        "q, d, kappa, cos q, sin q [M]": ("M D", 1, fast._phases,
                                         (pk.OxT, pk.OuT, pk.b, TT, mx, u, q, d, kap.copy(), c.copy(), s.copy())),
        "P = T Omega_x^T [M,D x D,M]": ("M^2 D", 1, _dot, (TT.T, pk.OxT, P)),
        "kappa cosh P, kappa sinh P (Taylor, doublings or exp) [M^2]":
            (("M^2", 1, fast._pairs_forward, (P, dmax, kap, Ap.copy(), Am.copy())) if kap.min() ** 2 > fast._KK_MIN
             else ("M^2", 1, fast._pairs_forward_safe, (P, d, Ap.copy(), Am.copy()))),
        "trace tau, gamma, Z [M^2]": ("M^2", 1, fast._trace_pass,
                                      (Ap, Am, c, s, pk.Bcc, pk.Bss, pk.Bsc, pk.BscT, Z.copy(), gc.copy(), gs.copy())),
        "alpha, beta, G, m0 [M D]": ("M D", 1, fast._rotated_weights,
                                     (pk.WcT, pk.WsT, kap, c, s, alT.copy(), beT.copy(), GmT.copy(), m0.copy())),
        "alpha^T Ap, beta^T Am [D,M x M,M]": ("M^2 D", 2, _dot, (alT, Ap, ApalT.copy())),
        "S_f (, C) [D,M x M,D]": ("M D^2", 2 + bool(delta), _dot, (ApalT, alT.T, dd)),
        "expected loss": ("D^2", 1, fast._loss_step,
                          (loss.weights, loss.C, loss.a[k], mx, Sx, np.zeros(D), np.zeros((D, D)))),
        # reverse
        "g_alpha, g_beta, X, Y (, g_G, g_T) [D,D x D,M]": ("D^2 M", 4 + 2 * bool(delta), _dot, (g_S, ApalT, XT)),
        "g_Ap, g_Am [M,D x D,M]": ("M^2 D", 2, _dot, (XT.T, alT, g_P.copy())),
        "pair adjoint g_P [M^2]": ("M^2", 1, fast._pairs_backward, (g_P, g_Am, 0.1, Ap, Am, Z, g_d)),
        "alpha, beta, G, m0 adjoint [M D]": ("M D", 1, fast._rotated_weights_backward,
                                             (pk.WcT, pk.WsT, kap, c, s, gAlT, gBeT, m0, gGmT, delta, g_c, g_s, g_kap)),
        "g_T = Omega_x^T g_P [D,M x M,M]": ("M^2 D", 1, _dot, (pk.OxT, g_P, gTT)),
        "g_S = g_T Omega_x [D,M x M,D]": ("M D^2", 1, _dot, (gTT, pk.Ox, mm)),
    }


def _time(f, args, R: int) -> float:
    """Seconds per call of ``f(*args)`` over R compiled repetitions. Stages that update an input in place
    (the pair adjoint, the weights adjoint) converge or grow linearly under repetition, with no
    subnormal numbers, so they are timed as they are."""
    _repeat(1, f, *args)
    t = time.perf_counter()
    _repeat(R, f, *args)
    return (time.perf_counter() - t) / R


def _layouts(Ds, M: int, rounds: int, R: int) -> dict:
    """Microseconds of the (M, M) x (M, D) products in the old and the current orientation, per D."""
    rng = np.random.default_rng(1)
    cases = {}
    for D in Ds:
        A = rng.standard_normal((M, M))
        A = A + A.T
        W = rng.standard_normal((M, D))
        WT = np.ascontiguousarray(W.T)
        cases[D] = {
            "Ap_alpha (M,M x M,D), previous": (_dot, (A, W, np.empty((M, D)))),
            "alpha^T Ap (D,M x M,M), current": (_dot, (WT, A, np.empty((D, M)))),
            "P = T Omega^T, Omega^T a transposed view, previous": (_dot, (W, W.T, np.empty((M, M)))),
            "P = T Omega^T, T^T and Omega^T contiguous, current": (_dot, (WT.T, WT, np.empty((M, M)))),
            "Ap_alpha, result allocated per call, previous": (_dot_alloc, (A, W)),
        }
    times = {D: {n: [] for n in c} for D, c in cases.items()}
    for _ in range(rounds):
        for D, c in cases.items():
            for name, (f, args) in c.items():
                times[D][name].append(_time(f, args, R))
    return {str(D): {n: 1e6 * float(np.min(v)) for n, v in tm.items()} for D, tm in times.items()}


def profile(cases, H: int, rounds: int = 15, R: int = 200, layout_Ds=tuple(range(8, 18)), starts=None) -> dict:
    """The stage split of :func:`eed.planner.fast.value_and_grad` for each ``(model, loss)`` in ``cases``,
    from ``starts[i] = (mu0, S0, U_seq)`` (default: a random mean, ``S0 = 1e-4 I``, random controls)."""
    from eed.planner import fast

    fast.warm_up()
    rng = np.random.default_rng(3)
    setups = []
    for n, (model, loss) in enumerate(cases):
        D, U = model.D, model.U
        pk = fast.pack(model.arrays, D)
        mu0, S0, u = ((0.3 * rng.standard_normal(D), 1e-4 * np.eye(D), rng.uniform(-1.0, 1.0, (H, U)))
                      if starts is None else starts[n])
        _, _, means, covs = fast.value_and_grad(pk, model.delta, mu0, S0, u, loss)
        M = pk.Ox.shape[0]
        ws = fast._workspace(M, D, H)
        sl = dict(zip(fast.SLOT_NAMES, (np.array(v) for v in fast._slots(*ws, H))))
        k = H - 1
        stages = _stages(fast, pk, model.delta, means[k].copy(), covs[k].copy(), u[k].copy(), loss, sl, k)
        kernel_args = (*pk, bool(model.delta), mu0, S0, u, loss.weights, loss.C, loss.a, *ws)
        setups.append((model, loss, pk, (mu0, S0, u), stages, kernel_args))
    times = [{name: [] for name in ("python call", "kernel", *st)} for *_, st, _ in setups]
    for _ in range(rounds):
        for (model, loss, pk, (mu0, S0, u), stages, kargs), tm in zip(setups, times):
            fast.value_and_grad(pk, model.delta, mu0, S0, u, loss)      # caches warm for both
            for _ in range(4):     # short bursts (10 calls): fewer of them are hit by preemption
                t = time.perf_counter()
                for _ in range(10):
                    fast.value_and_grad(pk, model.delta, mu0, S0, u, loss)
                tm["python call"].append((time.perf_counter() - t) / 10)
                tm["kernel"].append(_time(fast._value_and_grad, kargs, 10))
            for name, (_, n, f, args) in stages.items():
                tm[name].append(n * _time(f, args, R))
    out = []
    for (model, loss, pk, _, stages, _), tm in zip(setups, times):
        med = {n: 1e6 * float(np.median(v)) for n, v in tm.items()}
        low = {n: 1e6 * float(np.min(v)) for n, v in tm.items()}
        per_eval = {n: H * med[n] for n in stages}
        groups = {}
        for n, (g, *_) in stages.items():
            groups[g] = groups.get(g, 0.0) + per_eval[n]
        row = {"D": model.D, "U": model.U, "M": pk.Ox.shape[0], "H": H,
               "python_call_us": med["python call"], "kernel_us": med["kernel"],
               "python_overhead_us": med["python call"] - med["kernel"],
               "kernel_min_us": low["kernel"], "python_call_min_us": low["python call"],
               "stages_per_step_us": {n: med[n] for n in stages},
               "stages_per_step_min_us": {n: low[n] for n in stages},
               "groups_per_evaluation_us": groups,
               "remainder_us": med["kernel"] - sum(per_eval.values()),
               "remainder_min_us": low["kernel"] - H * sum(low[n] for n in stages)}
        out.append(row)
    return {"profile": out, "layouts_us": _layouts(layout_Ds, setups[0][2].Ox.shape[0], max(3, rounds // 3), R)}


def format_profile(doc: dict) -> str:
    """A plain-text table of :func:`profile`'s result (microseconds)."""
    rows = doc["profile"]
    names = list(rows[0]["stages_per_step_us"])
    head = "stage (per moment-matching step)".ljust(48) + "".join(f"  D={r['D']:>2} med/min" for r in rows)
    lines = [head]
    for n in names:
        lines.append(n[:48].ljust(48) + "".join(
            f"  {r['stages_per_step_us'][n]:6.2f}/{r['stages_per_step_min_us'][n]:6.2f}" for r in rows))
    lines.append("")
    lines.append("per evaluation (H steps)".ljust(48) + "".join(f"  D={r['D']:>2}        " for r in rows))
    for g in rows[0]["groups_per_evaluation_us"]:
        lines.append(f"  {g}".ljust(48) + "".join(f"  {r['groups_per_evaluation_us'][g]:13.1f}" for r in rows))
    for key, label in (("remainder_us", "  remainder (small loops, allocations)"),
                       ("remainder_min_us", "  remainder from the minima"), ("kernel_min_us", "kernel, no Python (min)"), ("kernel_us", "kernel, no Python"),
                       ("python_overhead_us", "Python call and dispatch overhead"), ("python_call_us", "value_and_grad from Python")):
        lines.append(label.ljust(48) + "".join(f"  {r[key]:13.1f}" for r in rows))
    lines.append("")
    lines.append("layouts (min us)".ljust(56) + "".join(f"  D={D:>2}" for D in doc["layouts_us"]))
    for n in next(iter(doc["layouts_us"].values())):
        lines.append(n[:56].ljust(56) + "".join(f"  {doc['layouts_us'][D][n]:5.2f}" for D in doc["layouts_us"]))
    return "\n".join(lines)
