"""Model-quality diagnostics (issue 5 item 9): the normalised error, the leave-trials-out split, the
H-step windows, planner statistics, and the ``eed diagnose`` / ``eed evaluate`` commands on tiny
synthetic runs written in the RunDir format."""

import argparse
import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed.learning import cli_evaluate
from eed.studies import cli_diagnose
from eed.studies import diagnose as dg
from eed.learning.config import LearnConfig
from eed.learning.dataset import Dataset
from eed.learning.rundir import RunDir
from eed.learning.trial import log_arrays
from eed.model.transition import TransitionModel

D = 9  # the eed state


def _dynamics(x, u, rng, noise=0.0):
    """A smooth, learnable toy transition: contraction, a mildly nonlinear term and the controls
    (which excite every dimension, so that every trial covers the same region)."""
    B = np.cos(np.arange(D)[:, None] * np.array([[0.7, 1.9]]))
    return 0.6 * x + 0.1 * np.sin(x) + 0.5 * B @ u + noise * rng.standard_normal(D)


def write_synthetic_run(path, n_trials=8, steps=40, seed=0, config=None, noise=0.0):
    """A run directory whose trials alternate DS (4 steps) and SS (rest of a cycle of 12) samples,
    with planner logs (source, hit bound) of known shares."""
    rng = np.random.default_rng(seed)
    rd = RunDir(path)
    rd.create(config or LearnConfig(samples_s=n_trials * steps / 40.0, n_frequencies=30))
    for trial in range(n_trials):
        ds = Dataset(D)
        x = rng.normal(0.0, 0.5, D)
        log = {"phase": [], "source": [], "plan_hit_bound": [], "t": []}
        for k in range(steps):
            phase = "DS" if k % 12 < 4 else "SS"
            u = rng.uniform(-1, 1, 1 if phase == "DS" else 2)
            xn = _dynamics(x, np.pad(u, (0, 2 - u.size)), rng, noise)
            crossed = k % 12 in (3, 11)
            ds.buffer(phase).add(x, u, xn, crossed, trial)
            log["phase"].append(0 if phase == "DS" else 1)
            log["source"].append(k % 4 if k % 4 < 3 else 0)  # plan 50 %, u* 25 %, explore 25 %
            log["plan_hit_bound"].append(k % 4 == 0)          # planned steps: every other one on a bound
            log["t"].append(k / 40.0)
            x = xn
        rd.save_trial(trial, {**ds.ds.to_arrays("ds"), **ds.ss.to_arrays("ss"), **log_arrays(log)},
                      {"samples_s": steps / 40.0, "distance_m": 0.0, "success": False, "reason": "fall"})
    return rd


class _Perfect:
    def __init__(self, data):
        self.lookup = {x.tobytes(): xn for x, xn in zip(data.X, data.Xn)}

    def predict(self, X, U):
        return np.array([self.lookup[x.tobytes()] for x in X]), np.zeros_like(X)


class _NoChange:
    def predict(self, X, U):
        return np.array(X, copy=True), np.zeros_like(X)


def _random_phase_data(n=400, seed=1):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, 3))
    U = rng.normal(size=(n, 1))
    change = rng.normal(0.0, [0.5, 2.0, 0.01], size=(n, 3))
    return dg.PhaseData(X, U, X + change, np.zeros(n, bool), np.repeat(np.arange(n // 50), 50))


def test_normalised_error_zero_for_perfect_one_for_no_change():
    data = _random_phase_data()
    assert np.allclose(dg.one_step_error(_Perfect(data), data), 0.0, atol=1e-12)
    e = dg.one_step_error(_NoChange(), data)
    # zero-mean changes: RMSE of "no change" = sqrt(var + mean^2) ~ std, whatever the scale per dimension
    assert e.shape == (3,)
    assert np.all(np.abs(e - 1.0) < 0.01)
    # a constant offset in the true change makes "no change" worse than no skill, exactly
    shifted = dg.PhaseData(data.X, data.U, data.Xn + np.array([1.0, 0.0, 0.0]), data.crossed, data.trial)
    ch = shifted.Xn - shifted.X
    expected = np.sqrt(np.mean(ch[:, 0] ** 2)) / ch[:, 0].std()
    assert dg.one_step_error(_NoChange(), shifted)[0] == pytest.approx(expected, rel=1e-12)
    assert expected > 1.5


def test_normalised_error_edge_cases():
    assert np.all(np.isnan(dg.normalised_rmse(np.ones((1, 2)), np.zeros((1, 2)))))
    e = dg.normalised_rmse(np.array([[1.0, 0.0], [1.0, 2.0]]), np.zeros((2, 2)))
    assert np.isnan(e[0]) and e[1] == pytest.approx(np.sqrt(2.0))
    with pytest.raises(ValueError):
        dg.normalised_rmse(np.zeros((3, 2)), np.zeros((3, 3)))


@given(st.lists(st.integers(1, 300), min_size=2, max_size=40), st.floats(0.05, 0.9))
def test_leave_trials_out_never_mixes_trials(sizes, frac):
    counts = {3 * i + 1: n for i, n in enumerate(sizes)}  # sparse, ordered trial ids
    train, test = dg.leave_trials_out(counts, frac)
    assert train and test
    assert set(train).isdisjoint(test) and sorted(train + test) == sorted(counts)
    assert max(train) < min(test)  # the held-out trials are the later ones
    held = sum(counts[t] for t in test)
    total = sum(sizes)
    # at least the requested share, unless everything but the first trial is already held out
    assert held >= frac * total or train == [min(counts)]
    # and minimal: without its first trial the test set would hold less than the share
    assert held - counts[test[0]] < frac * total
    for f in (0.25, 0.5, 1.0):
        pre = dg.training_prefix(train, counts, f)
        assert pre == train[:len(pre)] and pre
        assert sum(counts[t] for t in pre) <= f * sum(counts[t] for t in train) + 1e-9 or len(pre) == 1
    assert dg.training_prefix(train, counts, 1.0) == train


def test_leave_trials_out_needs_two_trials():
    with pytest.raises(ValueError):
        dg.leave_trials_out({0: 100}, 0.25)


def test_chain_starts_stay_inside_trials_and_phases():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(10, 2))
    Xn = np.vstack([X[1:], rng.normal(size=(1, 2))])
    trial = np.array([0, 0, 0, 0, 1, 1, 1, 1, 1, 1])
    Xn[6] += 1.0  # a phase switch after sample 6: x_next of 6 is not x of 7
    data = dg.PhaseData(X, np.zeros((10, 1)), Xn, np.zeros(10, bool), trial)
    assert dg.chain_starts(data, 1).tolist() == list(range(10))
    # windows of 3: inside trial 0 (0, 1), trial 1 without crossing the break between 6 and 7 (4, 7)
    assert dg.chain_starts(data, 3).tolist() == [0, 1, 4, 7]
    assert dg.chain_starts(data, 11).size == 0


class _LinearRollout:
    """Exact linear dynamics x' = A x + B u as a model with ``rollout`` (the TransitionModel API)."""

    def __init__(self, A, B):
        self.A, self.B = A, B

    def predict(self, X, U):
        return X @ self.A.T + U @ self.B.T, np.zeros_like(X)

    def rollout(self, mu, S, U_seq):
        out = []
        for u in U_seq:
            mu = self.A @ mu + self.B @ u
            out.append((mu, S))
        return out


def _linear_trials(A, B, n_trials=3, steps=30, seed=3):
    rng = np.random.default_rng(seed)
    X, U, Xn, trial = [], [], [], []
    for t in range(n_trials):
        x = rng.normal(size=A.shape[0])
        for _ in range(steps):
            u = rng.uniform(-1, 1, B.shape[1])
            xn = A @ x + B @ u
            X.append(x), U.append(u), Xn.append(xn), trial.append(t)
            x = xn
    return dg.PhaseData(np.array(X), np.array(U), np.array(Xn), np.zeros(len(X), bool), np.array(trial))


def test_h_step_error_scores_the_rollout_against_the_state_h_steps_later():
    rng = np.random.default_rng(0)
    A = np.eye(4) + 0.1 * rng.normal(size=(4, 4))
    B = rng.normal(size=(4, 2))
    data = _linear_trials(A, B)
    e3, windows = dg.h_step_error(_LinearRollout(A, B), data, 3)
    assert windows == 3 * 28
    assert np.allclose(e3, 0.0, atol=1e-9)
    # a model right for one step but wrong over three (A perturbed) is scored worse at H = 3 than at H = 1
    wrong = _LinearRollout(A + 0.05 * np.eye(4), B)
    assert np.all(dg.h_step_error(wrong, data, 3)[0] > dg.h_step_error(wrong, data, 1)[0])
    # "no change" over H steps scores >= ~1
    none = _LinearRollout(np.eye(4), np.zeros((4, 2)))
    assert np.all(dg.h_step_error(none, data, 3)[0] > 0.95)


def test_h1_moment_matching_rollout_equals_the_point_prediction():
    rng = np.random.default_rng(1)
    data = _linear_trials(np.eye(3) * 0.9, rng.normal(size=(3, 1)), n_trials=4, steps=25)
    model = TransitionModel(n_frequencies=20, seed=0).fit(data.X, data.U, data.Xn)
    e1 = dg.one_step_error(model, data)
    eh, windows = dg.h_step_error(model, data, 1)
    assert windows == len(data)
    np.testing.assert_allclose(eh, e1, rtol=1e-8)
    assert np.all(e1 < 0.5)


def test_planner_bound_stats_counts_planned_steps_only():
    logs = [{"log_phase": np.array([0, 0, 1, 1, 1, 1]), "log_source": np.array([0, 1, 0, 0, 2, 0]),
             "log_plan_hit_bound": np.array([1, 1, 0, 1, 1, 1], bool)}]
    s = dg.planner_bound_stats(logs)
    assert s["steps"] == 6
    assert s["source"] == {"plan": pytest.approx(4 / 6), "u*": pytest.approx(1 / 6),
                           "explore": pytest.approx(1 / 6)}
    assert s["hit_bound"]["DS"] == {"planned_steps": 1, "on_bound": 1.0}
    assert s["hit_bound"]["SS"] == {"planned_steps": 3, "on_bound": pytest.approx(2 / 3)}
    assert s["hit_bound"]["all"]["on_bound"] == pytest.approx(3 / 4)
    assert dg.planner_bound_stats([])["hit_bound"]["all"]["on_bound"] is None


def test_diagnose_on_a_synthetic_run(tmp_path):
    write_synthetic_run(tmp_path / "run")
    run = dg.load_run(tmp_path / "run")
    assert len(run.phases["DS"]) + len(run.phases["SS"]) == 8 * 40
    assert run.phases["SS"].U.shape[1] == 2 and run.names[0] == "phi_swg"
    # steps to the trial's end: the first step (k = 0, DS) is 39 from the end, the last (k = 39, DS) 0
    ss, ds = run.phases["SS"], run.phases["DS"]
    assert ds.to_end[ds.trial == 0].min() == 0 and ds.to_end[ds.trial == 0].max() == 39
    assert ss.to_end[ss.trial == 0].min() == 4 and ss.to_end[ss.trial == 0].max() == 35
    assert sorted(np.concatenate([ss.to_end[ss.trial == 2], ds.to_end[ds.trial == 2]])) == list(range(40))
    assert run.reasons == {t: "fall" for t in range(8)}
    res = dg.diagnose(run, dg.DiagnoseOptions(fractions=(0.5, 1.0), n_frequencies=30))
    assert res["split"]["train_trials"] + res["split"]["test_trials"] == 8
    assert res["split"]["test_s"] >= 0.25 * 8
    for ph in ("DS", "SS"):
        curve = res["phases"][ph]["curve"]
        assert [r["fraction"] for r in curve] == [0.5, 1.0]
        assert curve[0]["n_train"] < curve[1]["n_train"]
        full = curve[-1]
        assert len(full["one_step_out"]) == D and len(full["h_step_out"]) == D
        # learnable toy dynamics: the models have skill out of sample
        assert np.mean(full["one_step_out"]) < 0.6
    pl = res["planner"]
    assert pl["source"]["plan"] == pytest.approx(0.5)
    assert pl["hit_bound"]["all"]["on_bound"] == pytest.approx(0.5)
    text = dg.format_report(res)
    assert "phi_swg" in text and "E_S" in text and "box bound in 50%" in text


def _args(parser_module, argv):
    p = argparse.ArgumentParser()
    parser_module.add_arguments(p)
    return p.parse_args(argv)


def test_cli_diagnose_json_shape_and_plot(tmp_path, capsys):
    write_synthetic_run(tmp_path / "run", n_trials=6)
    png = tmp_path / "err.png"
    rc = cli_diagnose.run(_args(cli_diagnose, [str(tmp_path / "run"), "--json", "--fractions", "0.5,1",
                                               "--frequencies", "20", "--plot", str(png)]))
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"run", "state", "names", "options", "split", "phases", "planner"}
    assert out["options"]["n_frequencies"] == 20 and out["options"]["horizon"] == 3
    assert len(out["names"]) == D
    for ph in ("DS", "SS"):
        row = out["phases"][ph]["curve"][-1]
        assert set(row) >= {"fraction", "n_train", "one_step_out", "one_step_in", "h_step_out",
                            "one_step_out_noncrossed", "h_windows"}
        assert len(row["one_step_out"]) == D
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # bad input: a clear message and exit code 2
    assert cli_diagnose.run(_args(cli_diagnose, [str(tmp_path / "none")])) == 2
    assert cli_diagnose.run(_args(cli_diagnose, [str(tmp_path / "run"), "--fractions", "0,2"])) == 2
    assert cli_diagnose.run(_args(cli_diagnose, [str(tmp_path / "run"), "--search-iterations", "-1"])) == 2
    assert "eed diagnose:" in capsys.readouterr().err


def test_cli_evaluate_runs_saved_models(tmp_path, capsys):
    # short trials (0.5 s) on the replica with tiny models fitted on synthetic data
    cfg = LearnConfig(samples_s=2.0, n_frequencies=10, max_trial_s=0.5)
    rd = write_synthetic_run(tmp_path / "run", n_trials=2, config=cfg)
    data = rd.load_dataset(D)
    rd.save_models({ph.lower(): TransitionModel(n_frequencies=10).fit(*data.buffer(ph).arrays()).to_dict()
                    for ph in ("DS", "SS")})
    from eed.learning.mbrl import load_models

    assert set(load_models(rd)) == {"DS", "SS"}
    rc = cli_evaluate.run(_args(cli_evaluate, [str(rd.path), "--trials", "2", "--json"]))
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["trials"] == 2 and out["models"] == ["DS", "SS"]
    assert len(out["distances_m"]) == 2 and 0.0 <= out["success_rate"] <= 1.0
    assert out["reason"] in ("fall", "back", "target", "timeout")
    assert cli_evaluate.run(_args(cli_evaluate, [str(tmp_path / "nothing")])) == 2
    assert cli_evaluate.run(_args(cli_evaluate, [str(rd.path), "--trials", "0"])) == 2


def test_loss_quantities_agree_between_state_formulations():
    from eed.params import RobotParams
    from eed.states import STATE_FORMULATIONS

    r = RobotParams()
    eed_names = STATE_FORMULATIONS["eed"].names()
    std_names = STATE_FORMULATIONS["standard"].names()
    x = dict(phi_swg=0.3, psi_swg=-0.2, phi_sup=0.25, psi_sup=0.1, theta_T=-0.05)
    # standard: P_z = 0.5 m, P_R_dot = -0.2 m/s (E_R = 0.5 m 0.04), P_T_dot = -0.6 (signed E_T < 0), springs
    springs = np.array([0.01, -0.02, 0.03, 0.0])
    std = {**x, "phi_swg_dot": 0.0, "psi_swg_dot": 0.0, "phi_sup_dot": 0.0, "psi_sup_dot": 0.0,
           "P_z": 0.5, "P_R_dot": -0.2, "P_T_dot": -0.6, "theta_spr_1L": springs[0],
           "theta_spr_2L": springs[1], "theta_spr_1R": springs[2], "theta_spr_2R": springs[3]}
    E = [r.m * r.g * 0.5, 0.5 * r.m * 0.04, -0.5 * r.m * 0.36,
         0.5 * float(np.dot(np.asarray(r.spring_constants), springs ** 2))]
    eed = {**x, "E_g": E[0], "E_R": E[1], "E_T": E[2], "E_S": E[3]}
    q_std = dg.loss_quantities(std_names, [[std[n] for n in std_names]])
    q_eed = dg.loss_quantities(eed_names, [[eed[n] for n in eed_names]])
    assert q_eed["E_sum"][0] == pytest.approx(sum(E), rel=1e-12)
    assert q_std["E_sum"][0] == pytest.approx(sum(E), rel=1e-12)
    assert q_std["psi_swg_w"][0] == q_eed["psi_swg_w"][0] == pytest.approx(-0.25)


@given(st.lists(st.integers(1, 500), min_size=4, max_size=30), st.integers(2, 4))
def test_trial_folds_partition_consecutive_trials(sizes, k):
    counts = {2 * i: n for i, n in enumerate(sizes)}
    folds = dg.trial_folds(counts, k)
    flat = [t for f in folds for t in f]
    assert flat == sorted(counts)  # a partition into consecutive blocks, in order
    assert 1 <= len(folds) <= k and all(folds)


def test_pool_runs_keeps_trials_apart_and_cross_validation_shape(tmp_path):
    from eed.studies.datagen import cross_validated_errors

    runs = [dg.load_run(write_synthetic_run(tmp_path / f"r{i}", n_trials=4, seed=i).path) for i in range(2)]
    pooled = dg.pool_runs(runs)
    assert len(dg.samples_per_trial(pooled.phases)) == 8
    assert len(pooled.phases["SS"]) == len(runs[0].phases["SS"]) + len(runs[1].phases["SS"])
    res = cross_validated_errors(pooled, ["linear"], folds=4)
    for ph in ("DS", "SS"):
        v = res[ph]["variants"]["linear"]
        assert res[ph]["folds"] == 4 and len(v["all"]) == D
        assert np.nanmean(v["all"]) < 0.6  # the toy dynamics are nearly linear
        assert set(v["loss_quantities"]) == {"E_sum", "psi_swg_w"}
    with pytest.raises(ValueError):
        dg.trial_folds({0: 10}, 2)
