"""Options L26 (the frame at t + d from a learned model of the frame's dynamics, eed.options.frame)
and L27 (its hand-made control: the frame at constant acceleration, eed.learning.timing)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed.gait.phases import DS, SS, GaitPhase
from eed.learning.config import LearnConfig
from eed.learning.timing import extrapolate, extrapolate_accelerating
from eed.observation import SensorFrame, frame_from_vector, frame_vector
from tests.learning.short_runs import learn_until
from eed.options.frame import (ANGLES, FRAME, MIN_SAMPLES, N_FEATURES, RATES, FrameModel, features, hermite,
                               target, trial_frame_data)

T = 0.025
finite = st.floats(-3.0, 3.0, allow_nan=False)


def _frame(v, t=0.0):
    return frame_from_vector(np.asarray(v, dtype=float), t)


@given(st.lists(finite, min_size=4, max_size=4), st.floats(0.0, 1.0))
def test_hermite_is_exact_on_a_cubic(c, f):
    """Twin: the cubic ``p(s) = c0 + c1 s + c2 s^2 + c3 s^3`` and its derivative, evaluated directly."""
    def p(s):
        return c[0] + c[1] * s + c[2] * s**2 + c[3] * s**3

    def v(s):
        return c[1] + 2 * c[2] * s + 3 * c[3] * s**2

    got_p, got_v = hermite(p(0.0), v(0.0), p(T), v(T), f, T)
    assert got_p == pytest.approx(p(f * T), abs=1e-9)
    assert got_v == pytest.approx(v(f * T), abs=1e-7)


@given(st.lists(finite, min_size=20, max_size=20), st.lists(finite, min_size=20, max_size=20))
def test_the_label_at_one_period_is_the_next_frame_less_the_constant_rate_frame(a, b):
    f0, f1 = np.array(a), np.array(b)
    y = target(f0, f1, T, T)
    guess = frame_vector(extrapolate(_frame(f0), T))
    np.testing.assert_allclose(y[:9], f1[ANGLES] - guess[ANGLES], atol=1e-9)
    np.testing.assert_allclose(y[9:18], f1[RATES] - f0[RATES], atol=1e-9)
    np.testing.assert_allclose(y[18:], f1[18:] - f0[18:], atol=1e-9)
    assert np.allclose(target(f0, f1, 0.0, T), 0.0, atol=1e-12), "no lead: nothing to correct"


def _linear_data(W, n, seed):
    rng = np.random.default_rng(seed)
    X = np.c_[rng.normal(size=(n, N_FEATURES - 1)), np.ones(n)]
    return X, X @ W


def test_the_model_recovers_a_linear_law_and_round_trips():
    rng = np.random.default_rng(1)
    W = rng.normal(size=(N_FEATURES, 20)) * 0.01
    X, Y = _linear_data(W, 2000, 2)
    m = FrameModel(0.02).fit({"ds0": (X, Y)})
    mean, scale, w = m.params["ds0"]
    Xt, Yt = _linear_data(W, 50, 3)
    P = ((Xt - mean) / scale) @ w
    assert np.sqrt(np.mean((P - Yt) ** 2)) < 0.1 * np.sqrt(np.mean(Yt ** 2)), "ridge shrinks, but little at n = 2000"
    back = FrameModel.from_dict(m.to_dict())
    assert back.lead == 0.02 and set(back.params) == {"ds0"}
    np.testing.assert_array_equal(back.params["ds0"][2], w)


def test_a_phase_and_leg_with_too_few_samples_gets_no_model_and_keeps_the_constant_rate_frame():
    X, Y = _linear_data(np.zeros((N_FEATURES, 20)), MIN_SAMPLES - 1, 0)
    m = FrameModel(0.02).fit({"ss1": (X, Y)})
    assert m.params == {}
    f = _frame(np.linspace(-1, 1, 20), t=1.0)
    got = m.predict(GaitPhase(SS, 1), f, np.zeros(4), np.zeros(4))
    np.testing.assert_array_equal(frame_vector(got), frame_vector(extrapolate(f, 0.02)))


def test_the_prediction_is_the_constant_rate_frame_plus_the_learned_correction():
    """With a model whose correction is a known constant: angles and rates moved by it, forces kept."""
    r = np.arange(18) * 1e-3
    w = np.zeros((N_FEATURES, 18))
    w[-1] = r  # the intercept alone
    m = FrameModel(0.02, {"ds1": (np.zeros(N_FEATURES), np.ones(N_FEATURES), w)})
    f = _frame(np.linspace(-1, 1, 20), t=1.0)
    got = frame_vector(m.predict(GaitPhase(DS, 1), f, np.ones(4), np.ones(4)))
    base = frame_vector(extrapolate(f, 0.02))
    np.testing.assert_allclose(got[ANGLES], base[ANGLES] + r[:9], atol=1e-12)
    np.testing.assert_allclose(got[RATES], frame_vector(f)[RATES] + r[9:], atol=1e-12)
    np.testing.assert_array_equal(got[18:], frame_vector(f)[18:])
    other = m.predict(GaitPhase(DS, 0), f, np.ones(4), np.ones(4))  # no model for DS on leg 0
    np.testing.assert_array_equal(frame_vector(other), base)


@pytest.mark.parametrize("support", [0, 1])
def test_the_phase_is_read_in_the_predicted_forces_with_the_papers_rule(support):
    """Option L28: a model that predicts the support foot unloading gives SS (roles swapped) in DS;
    one that predicts the swing foot loading gives DS in SS; forces never go below 0."""
    def model(dF):
        w = np.zeros((N_FEATURES, 20))
        w[-1, 18:] = dF
        keys = [f"{p}{leg}" for p in ("ds", "ss") for leg in (0, 1)]
        return FrameModel(0.025, {k: (np.zeros(N_FEATURES), np.ones(N_FEATURES), w) for k in keys})

    v = np.zeros(20)
    v[18:] = 60.0
    f = _frame(v)
    unload = np.zeros(2)
    unload[support] = -100.0
    assert model(unload).predicted_phase(GaitPhase(DS, support), f, np.zeros(4), np.zeros(4)) == GaitPhase(SS, 1 - support)
    assert model(unload).forces(GaitPhase(DS, support), f, np.zeros(4), np.zeros(4))[support] == 0.0
    assert model(np.zeros(2)).predicted_phase(GaitPhase(DS, support), f, np.zeros(4), np.zeros(4)) == GaitPhase(DS, support)
    v[18 + 1 - support] = 0.0
    f = _frame(v)
    load = np.zeros(2)
    load[1 - support] = 30.0
    assert model(load).predicted_phase(GaitPhase(SS, support), f, np.zeros(4), np.zeros(4)) == GaitPhase(DS, support)
    assert model(np.zeros(2)).predicted_phase(GaitPhase(SS, support), f, np.zeros(4), np.zeros(4)) == GaitPhase(SS, support)
    with pytest.raises(ValueError, match="predict 'learned'"):
        LearnConfig(predict_switch="frame", predict="constant-rate", command_latency=25.0)


def test_training_pairs_each_frame_with_the_commands_still_acting_and_the_next_frame():
    rng = np.random.default_rng(0)
    F, C = rng.normal(size=(5, 20)), rng.normal(size=(5, 4))
    tracked = np.array([(0, 1), (0, 1), (1, 0), (1, 0), (0, 0)])
    data = trial_frame_data(F, C, tracked, 0.015, T)
    assert set(data) == {"ds1", "ss0"} and len(data["ds1"][0]) == 2 and len(data["ss0"][0]) == 2
    np.testing.assert_allclose(data["ds1"][0][0], features(F[0], np.zeros(4), np.zeros(4)))
    np.testing.assert_allclose(data["ss0"][0][1], features(F[3], C[2], C[1]))
    np.testing.assert_allclose(data["ss0"][1][1], target(F[3], F[4], 0.015, T))


@given(st.lists(finite, min_size=9, max_size=9), st.lists(finite, min_size=9, max_size=9),
       st.lists(finite, min_size=9, max_size=9), st.floats(0.0, 0.025))
def test_constant_acceleration_is_exact_on_a_uniformly_accelerating_motion(p0, v0, a, lead):
    """Twin: p(s) = p0 + v0 s + a s^2 / 2 sampled at -T and 0, then evaluated at ``lead``."""
    p0, v0, a = map(np.array, (p0, v0, a))

    def at(s):
        v = np.zeros(20)
        v[ANGLES], v[RATES] = p0 + v0 * s + 0.5 * a * s**2, v0 + a * s
        return _frame(v, t=1.0 + s)

    got = frame_vector(extrapolate_accelerating(at(0.0), at(-T), lead))
    want = frame_vector(at(lead))
    np.testing.assert_allclose(got[ANGLES], want[ANGLES], atol=1e-9)
    np.testing.assert_allclose(got[RATES], want[RATES], atol=1e-9)
    first = extrapolate_accelerating(at(0.0), None, lead)  # no previous frame: constant rates
    np.testing.assert_array_equal(frame_vector(first), frame_vector(extrapolate(at(0.0), lead)))


def test_the_options_are_validated_named_and_load_their_model():
    from eed.options import controls

    with pytest.raises(ValueError, match="predict"):
        LearnConfig(predict="oracle")
    cfg = LearnConfig(control_space="none", predict="learned", command_latency=25.0)
    assert "L26" in cfg.options_in_use()
    assert "L27" in LearnConfig(predict="constant-acceleration", command_latency=25.0).options_in_use()
    for extra in ({"control_space": "none", "predict_switch": "learned"}, {"ds_lookahead": 16, "plan_phases": "ds"}):
        kinds = controls(LearnConfig(predict="learned", command_latency=25.0, **extra)).model_kinds
        assert kinds["frame"] is FrameModel, extra


def test_a_learned_frame_run_fits_saves_and_uses_its_model(tmp_path):
    """A short u* + L26 run at 25 ms: the frame model is fitted from the trial logs, saved, reloaded,
    and an agent with it computes u* from its prediction (not L19's frame), which is nearer the
    replica's frame at t + d than L19's on most steps."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.mbrl import make_env
    from eed.learning.starts import reset_kwargs, trial_seed

    cfg = LearnConfig(control_space="none", predict="learned", predict_switch="ds-duration",
                      command_latency=25.0, samples_s=20.0, seed=0, max_trial_s=8.0)
    models, source = learn_until(cfg, tmp_path / "run", "never fitted: the whole budget")
    assert isinstance(models.get(FRAME), FrameModel) and models[FRAME].lead == 0.025 and models[FRAME].params
    env = make_env(cfg)
    agent = WalkingAgent(cfg, models, explore=False, controls=source)
    seed = trial_seed(cfg, 10_000)
    frame = env.reset(seed=seed, **reset_kwargs(cfg, seed))
    agent.begin_trial(frame, 10_000)
    errors, predicted = [], None
    for _ in range(60):
        command = agent.act(frame)
        if predicted is not None:  # the frame at t + d of the previous step is this one (d = one period)
            errors.append([np.abs(frame_vector(g) - frame_vector(frame))[ANGLES].sum() for g in predicted])
        predicted = (agent.acted.step.frame, extrapolate(frame, 0.025))
        frame = env.step(command)
        agent.observe(frame)
        if env.termination(frame) is not None:
            break
    errors = np.array(errors)
    assert len(errors) > 20
    assert np.mean(errors[:, 0] < errors[:, 1]) > 0.7, "the learned frame is nearer the truth than L19's on most steps"


# --- option L29: the learned switch given the learned frame ------------------------------------------

def test_the_switch_features_given_the_learned_frame_add_the_legs_state_at_t_plus_d():
    from eed.options.switch import AHEAD_FEATURES, FEATURES, features
    from eed.states import measure_leg
    from eed.learning.timing import swing_clearance

    rng = np.random.default_rng(0)
    now, ahead = _frame(rng.normal(size=20) * 0.3), _frame(rng.normal(size=20) * 0.3)
    for state in (GaitPhase(DS, 0), GaitPhase(DS, 1), GaitPhase(SS, 0), GaitPhase(SS, 1)):
        base = features(state, now, None)
        z = features(state, now, None, ahead=ahead)
        assert len(z) == len(FEATURES[state.phase]) + len(AHEAD_FEATURES[state.phase])
        np.testing.assert_array_equal(z[:len(base)], base)
        if state.phase == DS:
            leg = measure_leg(ahead, state.support)
            np.testing.assert_allclose(z[len(base):], [*leg.theta_spr, leg.L, leg.L_dot])
        else:
            leg = measure_leg(ahead, state.swing)
            np.testing.assert_allclose(z[len(base):], [swing_clearance(ahead, state.support), leg.L, leg.L_dot])


def test_a_switch_on_the_learned_frame_run_fits_both_models_and_reloads(tmp_path):
    """u* + L26 + L29 at 25 ms: the frame model is fitted first, the classifier on it (its inputs
    one wider per ahead feature), both saved and reloaded; the option needs the learned frame."""
    from eed.options.switch import AHEAD_FEATURES, FEATURES, SWITCH, SwitchModel

    with pytest.raises(ValueError, match="predict 'learned'"):
        LearnConfig(predict_switch="learned-frame", predict="constant-rate", command_latency=25.0)
    cfg = LearnConfig(control_space="none", predict="learned", predict_switch="learned-frame",
                      command_latency=25.0, samples_s=30.0, seed=0, max_trial_s=8.0)
    assert {"L26", "L29"} <= set(cfg.options_in_use())
    models, _ = learn_until(cfg, tmp_path / "run", SWITCH)
    assert isinstance(models.get(FRAME), FrameModel) and isinstance(models.get(SWITCH), SwitchModel)
    for phase, (mean, _, w) in models[SWITCH].params.items():
        assert len(mean) == len(FEATURES[phase]) + len(AHEAD_FEATURES[phase]) and len(w) == len(mean) + 1
