"""Option L23: the gait phase predicted to the moment a command acts (eed.learning.timing)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed import kinematics
from eed.gait.phases import DS, SS, GaitPhase
from eed.learning.config import LearnConfig
from eed.learning.timing import extrapolate, predicted_phase, swing_clearance
from eed.observation import SensorFrame, leg_slice
from eed.params import GaitParams
from tests import strategies as S
from tests.learning.short_runs import learn_until

G = GaitParams()


def _frame(jv, rates=None, F=(40.0, 60.0), t=0.0, theta_T=0.1):
    rates = np.zeros(9) if rates is None else np.asarray(rates, float)
    return SensorFrame(t=t, theta_act=np.asarray(jv[0], float), theta_spr=np.asarray(jv[1], float),
                       theta_act_dot=rates[:4], theta_spr_dot=rates[4:8], theta_T=theta_T,
                       theta_T_dot=float(rates[8]), F_foot=np.asarray(F, float))


@given(S.joint_vectors(), st.floats(-0.5, 0.5), st.sampled_from([0, 1]))
def test_swing_clearance_is_the_feet_height_difference_from_the_linkage(jv, theta_T, support):
    """Twin: the feet's world heights from the linkage's forward kinematics (Eq. 38 and the
    thigh / shin chain), not from the task-space leg length and orientation."""
    f = _frame(jv, theta_T=theta_T)
    z = [float(kinematics.foot_position_world((0.0, 0.0), *f.theta[leg_slice(leg)], theta_T)[1]) for leg in (0, 1)]
    assert swing_clearance(f, support) == pytest.approx(z[1 - support] - z[support], abs=1e-9)
    assert swing_clearance(f, 1 - support) == pytest.approx(-swing_clearance(f, support), abs=1e-12)


@given(S.joint_vectors(), st.sampled_from([DS, SS]), st.sampled_from([0, 1]))
def test_no_lead_is_the_measured_phase(jv, phase, support):
    state = GaitPhase(phase, support)
    assert predicted_phase(state, _frame(jv, t=0.025), _frame(jv, F=(0.0, 0.0)), 0.0) == state


def _ds_frames(F_before, F_now, support=0):
    jv = (np.zeros(4), np.zeros(4))
    F_prev, F = np.array([60.0, 60.0]), np.array([60.0, 60.0])
    F_prev[support], F[support] = F_before, F_now
    return _frame(jv, F=F_prev, t=0.0), _frame(jv, F=F, t=0.025)


@pytest.mark.parametrize("support", [0, 1])
def test_lift_off_is_predicted_from_the_support_force_rate(support):
    state = GaitPhase(DS, support)
    prev, now = _ds_frames(40.0, 20.0, support)          # falling 800 N/s: 5 N after 18.75 ms
    assert predicted_phase(state, now, prev, 0.015) == state
    assert predicted_phase(state, now, prev, 0.020) == GaitPhase(SS, 1 - support)  # roles swap
    prev, now = _ds_frames(20.0, 40.0, support)          # loading: no lift-off
    assert predicted_phase(state, now, prev, 0.025) == state
    assert predicted_phase(state, now, None, 0.025) == state     # no rate on the first step


def _ss_frame(support, lift_rate):
    """Both legs alike (clearance 0) but the swing leg's thigh turning at ``lift_rate``."""
    theta = np.array([2.0, 0.8, 2.0, 0.8])
    rates = np.zeros(9)
    rates[leg_slice(1 - support).start] = lift_rate
    return _frame((theta, np.zeros(4)), rates, F=(60.0, 0.0) if support == 0 else (0.0, 60.0))


@pytest.mark.parametrize("support", [0, 1])
def test_touchdown_is_predicted_when_the_swing_foot_comes_down_to_the_support_foot(support):
    state = GaitPhase(SS, support)
    for rate in (-3.0, 3.0):
        f = _ss_frame(support, rate)
        down = swing_clearance(extrapolate(f, 0.02), support) < swing_clearance(f, support)
        expected = GaitPhase(DS, support) if down else state
        assert predicted_phase(state, f, None, 0.02) == expected
    outcomes = {predicted_phase(state, _ss_frame(support, r), None, 0.02) for r in (-3.0, 3.0)}
    assert outcomes == {state, GaitPhase(DS, support)}, "one thigh direction lifts the foot, the other lowers it"


def test_the_option_is_validated_and_named():
    with pytest.raises(ValueError, match="predict_switch"):
        LearnConfig(predict_switch="oracle")
    assert "L23" in LearnConfig(predict_switch="constant-rate", command_latency=15.0).options_in_use()


# --- option L24: the learned switch ------------------------------------------------------------------

from eed.options.switch import FEATURES, SWITCH, MIN_EVENTS, SwitchModel, features, trial_switch_data  # noqa: E402


def _separable(n=200, seed=0):
    rng = np.random.default_rng(seed)
    Z = rng.normal(size=(n, 6))
    y = Z[:, 0] - 0.5 * Z[:, 2] > 0.3
    return Z, y


def test_the_classifier_learns_a_separating_rule_and_round_trips():
    Z, y = _separable()
    m = SwitchModel().fit({DS: (Z, y), SS: (Z, ~y)})
    p = np.array([m.probability(DS, z) for z in Z])
    assert np.mean((p > 0.5) == y) > 0.95
    assert np.mean(np.array([m.switches(SS, z) for z in Z]) == ~y) > 0.95
    back = SwitchModel.from_dict(m.to_dict())
    assert [back.probability(DS, z) for z in Z[:20]] == pytest.approx(list(p[:20]), abs=1e-12)


def test_a_phase_with_too_few_switches_gets_no_classifier_and_keeps_its_phase():
    Z, y = _separable()
    y = np.zeros(len(Z), bool)
    y[:MIN_EVENTS - 1] = True
    m = SwitchModel().fit({DS: (Z, y)})
    assert DS not in m.params and np.isnan(m.probability(DS, Z[0]))
    state = GaitPhase(DS, 1)
    assert m.predicted_phase(state, _frame((np.zeros(4), np.zeros(4))), None) == state


class _Always(SwitchModel):
    def switches(self, phase, z, liftoff_threshold=0.5):
        return True


@pytest.mark.parametrize("support", [0, 1])
def test_a_predicted_switch_swaps_the_roles_as_the_phase_rule_does(support):
    f = _frame((np.zeros(4), np.zeros(4)), F=(60.0, 60.0))
    assert _Always().predicted_phase(GaitPhase(DS, support), f, None) == GaitPhase(SS, 1 - support)
    assert _Always().predicted_phase(GaitPhase(SS, support), f, None) == GaitPhase(DS, support)


def test_labels_are_the_trackers_switch_in_the_next_frame():
    from eed.observation import frame_vector

    jv = (np.array([2.0, 0.8, 2.1, 0.7]), np.zeros(4))
    frames = [frame_vector(_frame(jv, F=(60.0, 60.0 - 10 * k))) for k in range(6)]
    tracked = [(0, 1), (0, 1), (1, 0), (1, 0), (0, 0), (0, 0)]  # DS, DS, lift-off, SS, touchdown, DS
    data = trial_switch_data(np.array(frames), np.array(tracked), 0.025 * np.arange(6))
    np.testing.assert_array_equal(data[DS][1], [False, True, False])
    np.testing.assert_array_equal(data[SS][1], [False, True])
    assert data[DS][0].shape == (3, len(FEATURES[DS])) and data[SS][0].shape == (2, len(FEATURES[SS]))
    # the DS features of step 1 hold the support (right) foot's force and its change
    assert data[DS][0][1][:2] == pytest.approx([50.0, -10.0])
    z = features(GaitPhase(SS, 0), frame_from_vector_t(frames[3]), frame_from_vector_t(frames[2]))
    np.testing.assert_allclose(data[SS][0][1], z)


def frame_from_vector_t(v):
    from eed.observation import frame_from_vector

    return frame_from_vector(v)


def test_a_learned_switch_run_fits_saves_and_uses_its_classifier(tmp_path):
    """A short u* + predictor + L24 run at 20 ms: the classifier is fitted from the trial logs,
    saved, reloaded with the run's other models, and an agent with it computes commands for the
    predicted phase (some step's phase differs from the tracker's)."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.mbrl import make_env
    from eed.learning.starts import reset_kwargs, trial_seed

    cfg = LearnConfig(control_space="none", predict="constant-rate", predict_switch="learned",
                      command_latency=20.0, samples_s=12.0, seed=0, max_trial_s=6.0)
    models, source = learn_until(cfg, tmp_path / "run", SWITCH)
    assert isinstance(models.get(SWITCH), SwitchModel) and set(models[SWITCH].params) == {DS, SS}
    env = make_env(cfg)
    agent = WalkingAgent(cfg, models, explore=False, controls=source)
    seed = trial_seed(cfg, 10_000)
    frame = env.reset(seed=seed, **reset_kwargs(cfg, seed))
    agent.begin_trial(frame, 10_000)
    differ = 0
    for _ in range(120):
        command = agent.act(frame)
        differ += agent.acted.step.gait_phase != agent.tracker.state
        frame = env.step(command)
        agent.observe(frame)
        if env.termination(frame) is not None:
            break
    assert differ > 0


def test_every_option_stack_names_the_switch_model_for_loading():
    from eed.options import controls

    for extra in ({}, {"ds_lookahead": 16, "plan_phases": "ds", "explore_noise": 0.5, "explore_width": 0.25},
                  {"control_space": "none"}):
        kinds = controls(LearnConfig(predict_switch="learned", command_latency=20.0, **extra)).model_kinds
        assert "switch" in kinds, extra
        if extra.get("ds_lookahead"):
            assert "look" in kinds


def test_the_fixed_ds_duration_predicts_lift_off_from_the_second_ds_step():
    """Option L25: in DS the command is computed for SS once the DS has lasted a step; SS as L23."""
    from eed.gait.phases import PhaseTracker
    from eed.learning.agent import WalkingAgent

    cfg = LearnConfig(control_space="none", predict="constant-rate", predict_switch="ds-duration",
                      command_latency=20.0)
    assert cfg.options_in_use() == ["L19", "L25"]
    from eed.options import controls

    agent = WalkingAgent(cfg, {}, explore=False, controls=controls(cfg))
    f = _frame((np.zeros(4), np.zeros(4)), F=(60.0, 60.0))
    agent.tracker = PhaseTracker(GaitPhase(DS, 0))
    assert agent.acting_phase(f) == GaitPhase(DS, 0)
    agent.tracker.steps_in_phase = 1
    assert agent.acting_phase(f) == GaitPhase(SS, 1)
    agent.tracker = PhaseTracker(GaitPhase(SS, 0))
    for rate in (-3.0, 3.0):
        g = _ss_frame(0, rate)
        assert agent.acting_phase(g) == predicted_phase(GaitPhase(SS, 0), g, None, 0.02)



def _constant_model(p: float) -> SwitchModel:
    """A classifier that gives every DS and SS step the switch probability ``p``."""
    b = np.log(p / (1 - p))
    return SwitchModel({ph: (np.zeros(len(FEATURES[ph])), np.ones(len(FEATURES[ph])), np.r_[np.zeros(len(FEATURES[ph])), b])
                        for ph in (DS, SS)})


def test_the_liftoff_threshold_moves_only_the_lift_off_decision():
    """Option L30: a lift-off is predicted above the threshold its reader asks for, a touchdown
    above one half; the threshold is 3 / (3 + 17)."""
    from eed.options.switch import LIFTOFF_THRESHOLD

    assert LIFTOFF_THRESHOLD == pytest.approx(0.15) and SwitchModel.LIFTOFF_THRESHOLD == LIFTOFF_THRESHOLD
    z_ds, z_ss = np.zeros(len(FEATURES[DS])), np.zeros(len(FEATURES[SS]))
    m = _constant_model(0.3)
    assert m.probability(DS, z_ds) == pytest.approx(0.3)
    assert m.switches(DS, z_ds, LIFTOFF_THRESHOLD) and not m.switches(DS, z_ds)
    assert not m.switches(SS, z_ss, LIFTOFF_THRESHOLD) and not m.switches(SS, z_ss)
    f = _frame((np.zeros(4), np.zeros(4)), F=(60.0, 60.0))
    assert m.predicted_phase(GaitPhase(DS, 0), f, None, liftoff_threshold=LIFTOFF_THRESHOLD) == GaitPhase(SS, 1)
    assert m.predicted_phase(GaitPhase(DS, 0), f, None) == GaitPhase(DS, 0)
    for bad in (0.0, 1.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="liftoff_threshold"):
            m.switches(DS, z_ds, bad)


def _agent(predict_switch: str, models: dict, explore: bool):
    from eed.gait.phases import PhaseTracker
    from eed.learning.agent import WalkingAgent
    from eed.options import controls

    cfg = LearnConfig(control_space="none", predict="constant-rate", predict_switch=predict_switch,
                      command_latency=25.0)
    agent = WalkingAgent(cfg, models, explore=explore, controls=controls(cfg))
    agent.tracker = PhaseTracker(GaitPhase(DS, 0))
    return agent


@pytest.mark.parametrize("how", ["learned-liftoff", "learned-liftoff-eval"])
def test_the_cautious_lift_off_reads_the_classifier_in_ds_and_l23_on_the_agents_frame_in_ss(how):
    """Options L30 and L31 (in an evaluation): in DS the classifier at 0.15 (a lift-off at P = 0.3,
    where L24 keeps DS), in SS L23's touchdown read in the frame the command is computed from (the
    classifier's touchdown at P = 0.9 is not read); without a classifier yet, the tracker's phase."""
    from eed.gait.phases import PhaseTracker

    assert LearnConfig(predict_switch=how, command_latency=25.0).options_in_use() == \
        [{"learned-liftoff": "L30", "learned-liftoff-eval": "L31"}[how]]
    f = _frame((np.zeros(4), np.zeros(4)), F=(60.0, 60.0))
    agent = _agent(how, {SWITCH: _constant_model(0.3)}, explore=False)
    assert agent.acting_phase(f) == GaitPhase(SS, 1)
    agent = _agent(how, {SWITCH: _constant_model(0.9)}, explore=False)
    agent.tracker = PhaseTracker(GaitPhase(SS, 0))
    for rate in (-3.0, 3.0):
        g = _ss_frame(0, rate)
        assert agent.acting_phase(g) == predicted_phase(GaitPhase(SS, 0), g, None, 0.025, ahead=agent.acting_frame(g))
    assert {agent.acting_phase(_ss_frame(0, r)).phase for r in (-3.0, 3.0)} == {DS, SS}
    assert _agent(how, {}, explore=False).acting_phase(f) == GaitPhase(DS, 0)


def test_l31_learning_trials_read_both_switches_as_l24():
    """Option L31 in a learning trial: L24's reading, the lift-off at one half and the touchdown by
    the classifier; L30 reads its lift-off at 0.15 in a learning trial too."""
    from eed.gait.phases import PhaseTracker

    f = _frame((np.zeros(4), np.zeros(4)), F=(60.0, 60.0))
    assert _agent("learned-liftoff-eval", {SWITCH: _constant_model(0.3)}, explore=True).acting_phase(f) == GaitPhase(DS, 0)
    assert _agent("learned-liftoff", {SWITCH: _constant_model(0.3)}, explore=True).acting_phase(f) == GaitPhase(SS, 1)
    for how in ("learned-liftoff-eval", "learned"):
        agent = _agent(how, {SWITCH: _constant_model(0.9)}, explore=True)
        agent.tracker = PhaseTracker(GaitPhase(SS, 0))
        assert agent.acting_phase(_ss_frame(0, 3.0)) == GaitPhase(DS, 0), how
