"""The DS lookahead model of deviation L14: its samples from a step log, its choice of kick, and
its persistence."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed.options.lookahead import DS_CODE, LookaheadModel, lookahead_samples


def _log(T=8, D=3, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(T, D))
    u = rng.normal(size=(T, 2))
    phase = np.array([0, 0, 1, 1, 1, 0, 1, 1][:T])
    E = rng.uniform(0.0, 3.0, size=(T, 4))
    E_star = np.full(T, 5.0)
    return x, u, phase, E, E_star


def test_samples_are_the_ds_steps_with_the_next_H_step_losses_padded_with_the_last_step():
    x, u, phase, E, E_star = _log()
    Z, Y = lookahead_samples(x, u, phase, E, E_star, H=3)
    ds = np.flatnonzero(phase == DS_CODE)  # steps 0, 1, 5
    assert Z.shape == (3, 4) and Y.shape == (3, 3)
    np.testing.assert_array_equal(Z[:, :3], x[ds])
    np.testing.assert_array_equal(Z[:, 3], u[ds, 0])  # the kick is the first control
    total = E.sum(1)
    loss = lambda t: -np.exp(-abs(5.0 - total[t]))  # noqa: E731  Eq. (21) at step t
    np.testing.assert_allclose(Y[0], [loss(1), loss(2), loss(3)])
    np.testing.assert_allclose(Y[1], [loss(2), loss(3), loss(4)])
    # step 5: steps 6, 7 exist, the third output repeats the last step (7)
    np.testing.assert_allclose(Y[2], [loss(6), loss(7), loss(7)])
    assert np.all((Y < 0) & (Y >= -1))


def test_samples_reject_bad_logs_and_skip_non_finite_rows():
    x, u, phase, E, E_star = _log()
    with pytest.raises(ValueError):
        lookahead_samples(x, u, phase, E, E_star, H=0)
    with pytest.raises(ValueError):
        lookahead_samples(x, u[:-1], phase, E, E_star, H=2)
    with pytest.raises(ValueError):
        lookahead_samples(x, u, phase, E[:, :3], E_star, H=2)
    x[1, 0] = np.nan
    Z, _ = lookahead_samples(x, u, phase, E, E_star, H=2)
    assert Z.shape[0] == 2
    Z, Y = lookahead_samples(x, u, np.ones(8, int), E, E_star, H=2)  # no DS step
    assert Z.shape == (0, 4) and Y.shape == (0, 2)


@pytest.fixture(scope="module")
def bowl():
    """Step losses that are smallest for the kick u = 0.5 + 0.3 x_0, whatever the other inputs."""
    rng = np.random.default_rng(1)
    X = rng.uniform(-1, 1, size=(600, 2))
    U = rng.uniform(-1.5, 1.5, size=600)
    best = 0.5 + 0.3 * X[:, 0]
    base = -np.exp(-2.0 * (U - best) ** 2)
    Y = np.stack([base, 0.8 * base], axis=1) + 0.01 * rng.normal(size=(600, 2))
    return LookaheadModel(n_frequencies=60, seed=0, candidates=31).fit(np.column_stack([X, U]), Y)


def test_choose_finds_the_kick_of_smallest_learned_loss(bowl):
    for x0 in (-0.8, 0.0, 0.7):
        u = bowl.choose(np.array([x0, 0.2]), -1.5, 1.5)
        assert u == pytest.approx(0.5 + 0.3 * x0, abs=0.15)
    # a box that excludes the optimum: its nearest edge
    assert bowl.choose(np.array([0.0, 0.0]), -1.5, -0.5) == pytest.approx(-0.5)


@given(lo=st.floats(-20, 20), width=st.floats(0, 10),
       x=st.lists(st.floats(-1e3, 1e3), min_size=2, max_size=2))
def test_choose_never_leaves_the_box(bowl, lo, width, x):
    u = bowl.choose(np.array(x), lo, lo + width)
    assert lo <= u <= lo + width


def test_choose_rejects_bad_boxes_and_states(bowl):
    for lo, hi in ((1.0, 0.0), (np.nan, 1.0), (0.0, np.inf)):
        with pytest.raises(ValueError):
            bowl.choose(np.zeros(2), lo, hi)
    with pytest.raises(ValueError):
        bowl.choose(np.zeros(3), 0.0, 1.0)
    with pytest.raises(ValueError):
        LookaheadModel(candidates=1)


def test_round_trip_predicts_the_same(bowl):
    back = LookaheadModel.from_dict(bowl.to_dict())
    x, u = np.array([0.3, -0.2]), np.linspace(-1, 1, 7)
    for a, b in zip(bowl.predict(x, u), back.predict(x, u)):
        np.testing.assert_array_equal(a, b)
    assert back.candidates == bowl.candidates and back.H == 2


def test_abs_error_target_is_the_loss_before_the_exponential():
    x, u, phase, E, E_star = _log()
    _, L = lookahead_samples(x, u, phase, E, E_star, H=3)
    _, A = lookahead_samples(x, u, phase, E, E_star, H=3, target="abs_error")
    np.testing.assert_allclose(L, -np.exp(-A))
    assert np.all(A >= 0)
    with pytest.raises(ValueError):
        lookahead_samples(x, u, phase, E, E_star, H=3, target="signed")
