"""The best-kick ceiling (eed.studies.kick_ceiling): leave-one-walk-out pick regrets from clean curves."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from eed.studies import kick_ceiling as kc

S = np.linspace(-1.0, 1.0, 9)


def _write(tmp_path, curves_by_walk, xs_by_walk, extra=True):
    paths = []
    for i, (curves, xs) in enumerate(zip(curves_by_walk, xs_by_walk)):
        states = []
        for c, x in zip(curves, xs):
            row = {"loss_kicks": list(map(float, c)), "x": list(map(float, x))}
            if extra:
                row.update(frame=list(map(float, x)) + [0.0, 1.0], qpos=[5.0 + i] + list(map(float, x)),
                           qvel=[0.0] * len(x))
            states.append(row)
        p = tmp_path / f"walk{i}.json"
        p.write_text(json.dumps({"states": states}))
        paths.append(p)
    return paths


def _walks(rng, n_walks, n_states, learnable):
    """Curves (s - b)^2 whose minimum b = tanh(x0) follows the state (learnable) or is random."""
    curves, xs = [], []
    for _ in range(n_walks):
        x = rng.normal(size=(n_states, 3))
        b = np.tanh(x[:, 0]) if learnable else rng.uniform(-1, 1, n_states)
        curves.append((S[None, :] - b[:, None]) ** 2)
        xs.append(x)
    return curves, xs


def test_a_learnable_best_kick_is_found_from_the_state_and_not_by_fixed_rules(tmp_path):
    rng = np.random.default_rng(0)
    paths = _write(tmp_path, *_walks(rng, 4, 60, learnable=True))
    r = kc.ceiling(paths)
    assert r["states"] == 240 and r["walks"] == 4 and r["inputs"] == ["frame", "sim", "x"]
    # each curve is an exact parabola: its own quadratic trend picks the best kick
    assert r["regret_own_quadratic_trend"] == pytest.approx(0.0, abs=1e-12)
    fixed = r["regret_fixed_index"]
    assert r["regret_upper_edge"] > 0.5 and fixed > 0.1
    for name in ("x", "frame", "sim"):
        assert r["predictors"][name]["knn 5"] < 0.25 * fixed
        assert r["predictors"][name]["ridge 1"] < 0.5 * fixed   # tanh is not linear: worse, still better
    assert "leave one walk out" in kc.format_ceiling(r)


def test_an_unpredictable_best_kick_is_not_found_better_than_by_a_fixed_rule(tmp_path):
    rng = np.random.default_rng(1)
    paths = _write(tmp_path, *_walks(rng, 5, 80, learnable=False))
    r = kc.ceiling(paths)
    for name in ("x", "sim"):
        for v in r["predictors"][name].values():
            assert v > 0.7 * r["regret_fixed_index"]


def test_the_held_out_walk_is_never_in_the_fit():
    """A predictor that memorises its training data would pick perfectly if the test walk leaked in."""
    rng = np.random.default_rng(2)
    groups = np.repeat([0, 1, 2], 20)
    X = rng.normal(size=(60, 3))
    L = rng.normal(size=(60, 9))
    seen = []

    def spy(Xtr, Ltr, Xte):
        seen.append(len(Xtr))
        rows = [np.flatnonzero((X == a).all(1))[0] for a in Xte]
        assert not any((Xtr == X[i]).all(1).any() for i in rows)
        return np.zeros((len(Xte), 9))
    kc.leave_one_group_out(groups, X, L, spy)
    assert seen == [40, 40, 40]


@settings(max_examples=30)
@given(st.integers(1, 40), st.integers(2, 12), st.integers(0, 2**31 - 1))
def test_pick_regret_is_nonnegative_and_zero_for_the_truth(n, K, seed):
    rng = np.random.default_rng(seed)
    L = rng.normal(size=(n, K))
    assert np.all(kc.pick_regret(L, rng.normal(size=(n, K))) >= 0.0)
    assert np.allclose(kc.pick_regret(L, L), 0.0)


def test_reports_without_the_full_state_use_x_only_and_bad_input_is_refused(tmp_path):
    rng = np.random.default_rng(3)
    paths = _write(tmp_path, *_walks(rng, 2, 10, learnable=True), extra=False)
    groups, L, inputs = kc.load_reports(paths)
    assert sorted(inputs) == ["x"] and L.shape == (20, 9) and sorted(set(groups)) == [0, 1]
    with pytest.raises(ValueError, match="two walks"):
        kc.load_reports(paths[:1])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"run": "x"}))
    with pytest.raises(ValueError, match="not a lookahead-check report"):
        kc.load_reports([bad, paths[0]])
    with pytest.raises(ValueError):
        kc.knn_predictor(0)
    with pytest.raises(ValueError):
        kc.ridge_predictor(-1.0)
    assert kc.main([str(paths[0])]) == 2
    assert kc.main([str(p) for p in paths]) == 0
