"""pMPC (Eq. 2): it never returns NaN or a control outside the boxes whatever the model (Hypothesis),
respects its caps, warm-starts, implements the ahead scheme (Sec. III-D) and does optimise."""

import types

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from eed.model.lgmff import LGMFFArrays
from eed.planner.losses import SaturatingLoss
from eed.planner.pmpc import PMPC, PMPCOptions, objective_numpy
from tests.model.helpers import fitted_transition

SLOW_OK = PMPCOptions(deadline=10.0)
"""The default 20 ms deadline would make results depend on the machine's load; the deadline has its own test."""

wild = st.floats(allow_nan=True, allow_infinity=True, width=64)
tame = st.floats(-1e3, 1e3, allow_nan=False)


@st.composite
def problems(draw):
    D, U, M, H = draw(st.integers(1, 4)), draw(st.integers(1, 2)), draw(st.integers(1, 5)), draw(st.integers(1, 3))
    el = st.one_of(tame, wild) if draw(st.booleans()) else tame
    arr = lambda shape: draw(arrays(np.float64, shape, elements=el))
    a = LGMFFArrays(Omega=arr((M, D + U)), b=arr(M), Wc=arr((M, D)), Ws=arr((M, D)), y_mean=arr(D),
                    noise_var=np.abs(arr(D)), Bcc=arr((M, M)), Bss=arr((M, M)), Bsc=arr((M, M)))
    model = types.SimpleNamespace(D=D, U=U, delta=draw(st.booleans()), arrays=a)
    mu = draw(arrays(np.float64, D, elements=tame))
    L = draw(arrays(np.float64, (D, D), elements=st.floats(-10, 10)))
    lo = draw(arrays(np.float64, (H, U), elements=st.floats(-10, 10)))
    width = draw(arrays(np.float64, (H, U), elements=st.floats(0, 10)))
    loss = SaturatingLoss(draw(arrays(np.float64, 2, elements=st.floats(0, 5))),
                          draw(arrays(np.float64, (2, D), elements=tame)),
                          draw(arrays(np.float64, (H, 2), elements=tame)))
    return model, mu, L @ L.T, loss, lo, lo + width, H


@given(problems(), st.booleans())
def test_plan_is_finite_and_inside_the_boxes_whatever_the_model(fast_kernels, problem, use_fast):
    model, mu, S, loss, lo, hi, H = problem
    planner = PMPC(model, PMPCOptions(H=H, max_evaluations=8, deadline=1.0, fast=use_fast))
    with np.errstate(all="ignore"):
        for _ in range(2):                      # the second plan is warm-started
            r = planner.plan(mu, S, loss, lo, hi)
            assert r.u.shape == lo.shape
            assert np.all(np.isfinite(r.u))
            assert np.all(r.u >= lo) and np.all(r.u <= hi)
            assert not np.isnan(r.value)
            assert 1 <= r.evaluations <= 8
            assert r.hit_bound.shape == lo.shape


@pytest.fixture(scope="module")
def problem():
    model = fitted_transition(D=3, U=2, M=15, seed=11)
    H = 3
    loss = SaturatingLoss(np.ones(1), np.array([[1.0, 1.0, 0.0]]), np.full((H, 1), 0.4))
    return model, loss, -np.ones((H, 2)), np.ones((H, 2))


def test_plan_improves_on_the_start_and_on_random_controls(fast_kernels, problem):
    model, loss, lo, hi = problem
    mu, S = np.zeros(3), 1e-3 * np.eye(3)
    r = PMPC(model, SLOW_OK).plan(mu, S, loss, lo, hi)
    v0 = objective_numpy(model.arrays, True, mu, S, 0.5 * (lo + hi), loss)[0]
    rng = np.random.default_rng(0)
    random_values = [objective_numpy(model.arrays, True, mu, S, rng.uniform(lo, hi), loss)[0]
                     for _ in range(200)]
    assert r.value < v0
    assert r.value <= min(random_values) + 1e-6
    assert abs(r.value - objective_numpy(model.arrays, True, mu, S, r.u, loss)[0]) < 1e-12
    # the rollout returned for plotting is the rollout of the plan
    assert np.allclose(r.means[1:], [m for m, _ in model.rollout(mu, S, r.u)], atol=1e-12)


def test_fast_and_readable_planners_agree(fast_kernels, problem):
    model, loss, lo, hi = problem
    mu, S = np.array([0.1, -0.2, 0.3]), 1e-3 * np.eye(3)
    rf = PMPC(model, PMPCOptions(fast=True, deadline=10.0)).plan(mu, S, loss, lo, hi)
    rn = PMPC(model, PMPCOptions(fast=False, deadline=10.0)).plan(mu, S, loss, lo, hi)
    assert rf.status == rn.status == "converged" and rf.evaluations == rn.evaluations
    assert np.max(np.abs(rf.u - rn.u)) < 1e-6 and abs(rf.value - rn.value) < 1e-9


def test_caps_warm_start_and_ahead(fast_kernels, problem):
    model, loss, lo, hi = problem
    mu, S = np.zeros(3), 1e-3 * np.eye(3)
    r = PMPC(model, PMPCOptions(max_evaluations=3)).plan(mu, S, loss, lo, hi)
    assert r.evaluations <= 3
    r = PMPC(model, PMPCOptions(deadline=0.0)).plan(mu, S, loss, lo, hi)
    assert r.evaluations == 1 and r.status == "deadline"
    planner = PMPC(model, SLOW_OK)
    first = planner.plan(mu, S, loss, lo, hi)
    shifted = planner.warm_start(lo, hi)
    assert np.array_equal(shifted[:-1], first.u[1:]) and np.array_equal(shifted[-1], first.u[-1])
    assert np.array_equal(planner.warm_start(lo, np.minimum(hi, 0.0)),
                          np.clip(shifted, lo, np.minimum(hi, 0.0)))
    planner.reset()
    assert np.array_equal(planner.warm_start(lo, hi), 0.5 * (lo + hi))
    # ahead scheme: plan from p(x_{t+1}) = f_M(p(x_t), u_now)
    u_now = np.array([0.3, -0.1])
    ahead = PMPC(model, SLOW_OK).plan_ahead(mu, S, u_now, loss, lo, hi)
    mu1, S1 = model.step(mu, S, u_now)
    direct = PMPC(model, SLOW_OK).plan(mu1, S1, loss, lo, hi)
    assert np.array_equal(ahead.u, direct.u) and np.array_equal(ahead.means[0], mu1)
    assert np.array_equal(ahead.extras["predicted_next"][1], S1)


def test_bad_planner_input(problem):
    model, loss, lo, hi = problem
    planner = PMPC(model)
    with pytest.raises(ValueError, match="lo > hi"):
        planner.plan(np.zeros(3), np.eye(3), loss, hi, lo - 3)
    with pytest.raises(ValueError, match="shape"):
        planner.plan(np.zeros(3), np.eye(3), loss, lo[:2], hi[:2])
    with pytest.raises(ValueError, match="NaN"):
        planner.plan(np.zeros(3), np.eye(3), loss, lo, np.full_like(hi, np.nan))
    with pytest.raises(ValueError, match="loss"):
        planner.plan(np.zeros(3), np.eye(3), SaturatingLoss(np.ones(1), np.ones((1, 3)), np.zeros((2, 1))), lo, hi)
    with pytest.raises(ValueError, match="positive semi-definite"):
        planner.plan(np.zeros(3), -np.eye(3), loss, lo, hi)


def _counting_clock(planner, monkeypatch, eval_s):
    """A fake clock for the planner module that advances ``eval_s`` per objective evaluation, and the
    list of the clock's readings at the start of each evaluation."""
    import eed.planner.pmpc as pmpc_module

    clock = {"t": 0.0}
    starts = []
    monkeypatch.setattr(pmpc_module.time, "perf_counter", lambda: clock["t"])
    monkeypatch.setattr(pmpc_module.time, "monotonic", lambda: 100.0 + clock["t"])
    objective = planner.objective

    def timed(*a, **k):
        starts.append(clock["t"])
        out = objective(*a, **k)
        clock["t"] += eval_s
        return out

    planner.objective = timed
    return starts


def test_the_deadline_stops_before_an_evaluation_that_would_end_past_it(fast_kernels, problem, monkeypatch):
    model, loss, lo, hi = problem
    mu, S = np.zeros(3), 1e-3 * np.eye(3)
    planner = PMPC(model, PMPCOptions(deadline=0.010, ftol=0.0, pgtol=0.0))
    starts = _counting_clock(planner, monkeypatch, eval_s=0.004)
    r = planner.plan(mu, S, loss, lo, hi)
    # evaluations at t = 0 and 4 ms; a third, from 8 ms, would end at 12 ms: not started
    assert r.status == "deadline" and r.evaluations == 2 and starts == [0.0, 0.004]
    assert r.elapsed <= 0.010


def test_the_plans_rollout_is_its_best_evaluations_with_no_extra_one(fast_kernels, problem, monkeypatch):
    model, loss, lo, hi = problem
    mu, S = np.zeros(3), 1e-3 * np.eye(3)
    planner = PMPC(model, SLOW_OK)
    starts = _counting_clock(planner, monkeypatch, eval_s=0.0)
    r = planner.plan(mu, S, loss, lo, hi)
    assert len(starts) == r.evaluations  # every objective call was an optimiser evaluation
    value, _, means, covs = PMPC(model, SLOW_OK).objective(mu, S, r.u, loss)
    assert np.array_equal(r.means, means) and np.array_equal(r.covs, covs) and value == r.value


def test_an_absolute_until_stops_the_plan_like_the_deadline(fast_kernels, problem, monkeypatch):
    model, loss, lo, hi = problem
    mu, S = np.zeros(3), 1e-3 * np.eye(3)
    planner = PMPC(model, PMPCOptions(deadline=10.0, ftol=0.0, pgtol=0.0))
    starts = _counting_clock(planner, monkeypatch, eval_s=0.004)
    r = planner.plan(mu, S, loss, lo, hi, until=100.010)  # the fake monotonic clock starts at 100 s
    assert r.status == "deadline" and starts == [0.0, 0.004]

def test_in_flight_objective_is_the_rollout_of_the_paired_inputs_and_its_gradient_is_exact(fast_kernels, problem):
    """Deviation L21: with the command in flight as a model input (U = 2 x 1 here) the objective is
    the rollout over ``[u_{k-1}, u_k]`` (u_0 the command in flight), and dL/du_k gathers u_k's two
    slots: checked against central differences of the value, on both paths."""
    from eed.planner.pmpc import in_flight_inputs

    model, loss, _, _ = problem                      # a model with 2 control inputs: [in flight, new]
    H = 3
    mu, S = np.array([0.1, -0.2, 0.3]), 1e-3 * np.eye(3)
    u_seq, in_flight = np.array([[0.2], [-0.4], [0.5]]), np.array([0.7])
    C = in_flight_inputs(in_flight, u_seq)
    assert np.array_equal(C, [[0.7, 0.2], [0.2, -0.4], [-0.4, 0.5]])
    for fast in (True, False):
        planner = PMPC(model, PMPCOptions(fast=fast, deadline=10.0))
        value, grad, means, _ = planner.objective(mu, S, u_seq, loss, in_flight)
        assert grad.shape == (H, 1)
        assert abs(value - objective_numpy(model.arrays, True, mu, S, C, loss)[0]) < 1e-10
        assert np.allclose(means[1:], [m for m, _ in model.rollout(mu, S, C)], atol=1e-10)
        eps = 1e-6
        for k in range(H):
            up, dn = u_seq.copy(), u_seq.copy()
            up[k, 0] += eps
            dn[k, 0] -= eps
            fd = (planner.objective(mu, S, up, loss, in_flight)[0] - planner.objective(mu, S, dn, loss, in_flight)[0]) / (2 * eps)
            assert abs(grad[k, 0] - fd) < 1e-6 * max(1.0, abs(fd))
    # the plan is over u alone, inside its (H, 1) box, and a wrong width is refused
    r = PMPC(model, SLOW_OK).plan(mu, S, loss, -np.ones((H, 1)), np.ones((H, 1)), in_flight=in_flight)
    assert r.u.shape == (H, 1) and np.all(np.abs(r.u) <= 1.0)
    assert r.value <= PMPC(model, SLOW_OK).objective(mu, S, np.zeros((H, 1)), loss, in_flight)[0] + 1e-12
    with pytest.raises(ValueError, match="in flight"):
        PMPC(model, SLOW_OK).plan(mu, S, loss, -np.ones((H, 2)), np.ones((H, 2)), in_flight=np.zeros(2))
