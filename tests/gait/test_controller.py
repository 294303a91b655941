"""Controller of Sec. IV-C3: holds, torso loop sign, task -> actuator mapping, clamp."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed import kinematics
from eed.actuation import joint_limits
from eed.gait import controller as ctl
from eed.gait.phases import GaitPhase
from eed.observation import LEFT, RIGHT, SensorFrame
from eed.params import DEG, GaitParams, RobotParams
from eed.states import measure
from tests import strategies as S

R, G = RobotParams(), GaitParams()
GAINS = ctl.HoldGains()


def frame_from_task(phi, psi, theta_T, theta_T_dot=0.0, F=(100.0, 100.0)):
    """A sensor frame with legs (left, right) at task angles phi, psi and no spring deflection."""
    theta = np.empty(4)
    for leg in (LEFT, RIGHT):
        theta[2 * leg: 2 * leg + 2] = kinematics.local_from_task(phi[leg], psi[leg])
    z = np.zeros(4)
    return SensorFrame(t=0.0, theta_act=theta, theta_spr=z, theta_act_dot=z, theta_spr_dot=z,
                       theta_T=theta_T, theta_T_dot=theta_T_dot, F_foot=np.array(F))


# --- torso loop sign: closed form with a planted support foot ---------------------------------------


@given(st.floats(-15 * DEG, 15 * DEG), st.floats(-20 * DEG, 20 * DEG).filter(lambda e: abs(e) > 1e-4))
def test_chosen_torso_sign_reduces_the_pitch_error_and_the_literal_sign_grows_it(psi_sup_w, err):
    """Planted foot, psi_sup^w frozen over one 25 ms step: theta_T = psi_sup^w - psi_sup (Eq. 33)."""
    theta_T = G.theta_T_ss + err
    psi_sup = psi_sup_w - theta_T
    _, psi_sup_dot = ctl.ss_holds(G.phi_min, theta_T, GAINS, G)
    theta_T_next = psi_sup_w - (psi_sup + R.dt * psi_sup_dot)
    assert abs(theta_T_next - G.theta_T_ss) == pytest.approx((1 - GAINS.K_torso * R.dt) * abs(err))
    assert abs(theta_T_next - G.theta_T_ss) < abs(err)
    # the paper's literal "(-5 deg - theta_T)" as the psi_sup rate: the error grows
    literal = GAINS.K_torso * (G.theta_T_ss - theta_T)
    theta_T_lit = psi_sup_w - (psi_sup + R.dt * literal)
    assert abs(theta_T_lit - G.theta_T_ss) > abs(err)


def test_torso_loop_settles_with_a_moving_pendulum_and_one_step_delay():
    """Support leg rotating at 1 rad/s (walking), command applied one step late: the torso error
    settles at the steady lag psi_w_dot / K_T = 0.2 rad (11.5 deg, a property of a P hold) and
    does not run away."""
    psi_w, theta_T = -14 * DEG, 5 * DEG
    psi_sup = psi_w - theta_T
    pending = 0.0
    errs = []
    for _ in range(40):
        _, cmd = ctl.ss_holds(G.phi_min, theta_T, GAINS, G)
        psi_sup += R.dt * pending
        pending = cmd
        psi_w += R.dt * 1.0
        theta_T = psi_w - psi_sup
        errs.append(theta_T - G.theta_T_ss)
    assert errs[-1] == pytest.approx(1.0 / GAINS.K_torso, abs=1e-3)
    assert abs(errs[-1] - errs[-2]) < 1e-4


def test_torso_feedforward_option_removes_the_lag():
    """Same kinematic model, option torso_feedforward: the support rotation rate is fed forward and
    the torso settles at -5 deg instead of 0.2 rad off."""
    ff = ctl.HoldGains(torso_feedforward=True)
    psi_w, theta_T, rate = -14 * DEG, 5 * DEG, 1.0
    psi_sup = psi_w - theta_T
    for _ in range(60):
        _, cmd = ctl.ss_holds(G.phi_min, theta_T, ff, G, psi_sup_w_dot=rate)
        psi_sup += R.dt * cmd
        psi_w += R.dt * rate
        theta_T = psi_w - psi_sup
    assert theta_T == pytest.approx(G.theta_T_ss, abs=1e-3)
    # off by default: the rate is ignored
    assert ctl.ss_holds(G.phi_min, 0.0, GAINS, G, psi_sup_w_dot=rate)[1] == ctl.ss_holds(G.phi_min, 0.0)[1]


def test_gain_choice_rationale_delayed_loop_roots():
    """e_{k+1} = e_k - K dt e_{k-1}: real roots iff K dt <= 1/4 (K <= 10/s at 40 Hz)."""
    for K, real in ((GAINS.K_length, True), (GAINS.K_torso, True), (20.0, False)):
        roots = np.roots([1.0, -1.0, K * R.dt])
        assert np.all(np.abs(roots) < 1)
        assert bool(np.all(np.abs(roots.imag) < 1e-9)) is real
    assert np.max(np.abs(np.roots([1.0, -1.0, 20.0 * R.dt]))) == pytest.approx(np.sqrt(0.5))


# --- holds and commands by hand ---------------------------------------------------------------------


def test_ds_holds_by_hand():
    phi_swg, psi_swg, psi_sup, theta_T = 20 * DEG, -5 * DEG, 10 * DEG, -3 * DEG
    got = ctl.ds_holds(phi_swg, psi_swg, psi_sup, theta_T, GAINS)
    want = (10.0 * (14 - 20) * DEG, 10.0 * ((-14 + 3) - (-5)) * DEG, 10.0 * ((14 + 3) - 10) * DEG)
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_task_command_uses_u_for_the_controlled_joint_and_holds_the_rest():
    m = measure(frame_from_task([16 * DEG, 18 * DEG], [12 * DEG, -10 * DEG], -4 * DEG), LEFT)
    joint = ctl.HoldGains(length_hold="joint")
    ds = ctl.task_command(GaitPhase("DS", LEFT), m, [-3.0], joint)
    assert ds.phi_sup_dot == -3.0
    np.testing.assert_allclose([ds.phi_swg_dot, ds.psi_swg_dot, ds.psi_sup_dot],
                               ctl.ds_holds(m.swg.phi, m.swg.psi, m.sup.psi, m.theta_T), atol=1e-12)
    ss = ctl.task_command(GaitPhase("SS", LEFT), m, [2.0, -1.0], joint)
    assert (ss.phi_swg_dot, ss.psi_swg_dot) == (2.0, -1.0)
    assert ss.phi_sup_dot == pytest.approx(10.0 * (14 - 16) * DEG)
    assert ss.psi_sup_dot == pytest.approx(5.0 * (-4 + 5) * DEG)
    # default: leg-length holds on the actuator-side phi (here 15 deg left = support, 17 deg right)
    act = ctl.task_command(GaitPhase("SS", LEFT), m, [2.0, -1.0], phi_act=[15 * DEG, 17 * DEG])
    assert act.phi_sup_dot == pytest.approx(10.0 * (14 - 15) * DEG)
    assert act.psi_sup_dot == ss.psi_sup_dot
    act = ctl.task_command(GaitPhase("DS", LEFT), m, [-3.0], phi_act=[15 * DEG, 17 * DEG])
    assert act.phi_swg_dot == pytest.approx(10.0 * (14 - 17) * DEG)
    with pytest.raises(ValueError):
        ctl.task_command(GaitPhase("DS", LEFT), m, [-3.0, 0.0, 0.0], joint)
    with pytest.raises(ValueError, match="phi_act"):
        ctl.task_command(GaitPhase("SS", LEFT), m, [2.0, -1.0])
    with pytest.raises(ValueError):
        ctl.task_command(GaitPhase("SS", LEFT), m, [1.0], joint)
    with pytest.raises(ValueError):
        ctl.task_command(GaitPhase("DS", LEFT), m, [np.inf], joint)


def test_actuator_inner_angles_ignore_the_springs():
    frame = frame_from_task([16 * DEG, 20 * DEG], [5 * DEG, -5 * DEG], 0.0)
    np.testing.assert_allclose(ctl.actuator_inner_angles(frame), [16 * DEG, 20 * DEG], atol=1e-12)
    # deflect the springs: the joint phi changes, the actuator-side phi does not
    spr = np.array([0.02, -0.03, 0.0, 0.01])
    loaded = SensorFrame(t=0.0, theta_act=frame.theta_act - spr, theta_spr=spr,
                         theta_act_dot=np.zeros(4), theta_spr_dot=np.zeros(4), theta_T=0.0,
                         theta_T_dot=0.0, F_foot=np.array([100.0, 100.0]))
    want = kinematics.task_from_local(loaded.theta_act[[0, 2]], loaded.theta_act[[1, 3]])[0]
    np.testing.assert_allclose(ctl.actuator_inner_angles(loaded), want, atol=1e-12)
    assert ctl.actuator_inner_angles(loaded)[0] != pytest.approx(measure(loaded, LEFT).sup.phi)


def _stance_mode_damping(K, hold, spring_damping=1.405, delay=False):
    """Damping ratio of the stance spring mode of a 1-D model: torso mass m on the radial spring
    k_r = 2 k / a^2 with damper c_r = 2 c / a^2 (a = l_leg sin 14 deg), in series with the actuator
    position x_a, commanded x_a_dot = -K (measured length) every 25 ms (zero-order hold)."""
    import scipy.linalg

    a = R.l_leg * np.sin(14 * DEG)
    kr, cr = 2 * R.k_thigh / a**2, 2 * spring_damping / a**2
    A = np.array([[0, 1, 0], [-kr / R.m, -cr / R.m, kr / R.m], [0, 0, 0]])
    B = np.array([[0], [cr / R.m], [1]])
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, 4))]]) * R.dt)
    Ad, Bd = M[:3, :3], M[:3, 3:]
    C = np.array([[1.0, 0, 0]]) if hold == "joint" else np.array([[0, 0, 1.0]])
    Acl = np.block([[Ad, Bd], [-K * C, np.zeros((1, 1))]]) if delay else Ad - K * Bd @ C
    s = np.log(np.linalg.eigvals(Acl).astype(complex)) / R.dt
    mode = max((x for x in s if abs(x.imag) > 1.0), key=lambda x: x.real)
    return -mode.real / abs(mode)


def test_length_hold_choice_rationale_stance_mode_damping():
    """The claim in HoldGains.length_hold: holding the spring-inclusive length takes the stance
    mode's damping from 0.20 to ~0.07 at 10/s and below 0 at 20/s; the actuator-side hold keeps it."""
    assert _stance_mode_damping(0.0, "joint") == pytest.approx(0.20, abs=0.005)
    assert _stance_mode_damping(GAINS.K_length, "actuator") == pytest.approx(0.20, abs=0.005)
    assert _stance_mode_damping(GAINS.K_length, "actuator", delay=True) == pytest.approx(0.20, abs=0.005)
    assert _stance_mode_damping(GAINS.K_length, "joint") == pytest.approx(0.074, abs=0.005)
    assert _stance_mode_damping(GAINS.K_length, "joint", delay=True) < 0.15
    assert _stance_mode_damping(20.0, "joint") < 0.0


def test_actuator_mapping_by_hand_and_round_trip():
    cmd = ctl.TaskCommand(phi_swg_dot=1.0, psi_swg_dot=-0.5, phi_sup_dot=-2.0, psi_sup_dot=0.25)
    u = ctl.actuator_velocities(cmd, support=RIGHT)
    # left = swing: t1 = -1 + 0.5, t2 = 1 + 0.5; right = support: t1 = 2 - 0.25, t2 = -2 - 0.25
    np.testing.assert_allclose(u, [-0.5, 1.5, 1.75, -2.25])
    phi_dot, psi_dot = kinematics.task_rates_from_local(u[[0, 2]], u[[1, 3]])
    np.testing.assert_allclose(phi_dot, [1.0, -2.0])
    np.testing.assert_allclose(psi_dot, [-0.5, 0.25])


frames = st.builds(
    lambda jv, tT: SensorFrame(t=0.0, theta_act=jv[0], theta_spr=jv[1], theta_act_dot=np.zeros(4),
                               theta_spr_dot=np.zeros(4), theta_T=tT, theta_T_dot=0.0,
                               F_foot=np.array([50.0, 50.0])),
    S.joint_vectors(), S.theta_T)


@given(frames, st.sampled_from(["DS", "SS"]), st.sampled_from([LEFT, RIGHT]),
       st.lists(st.floats(-50, 50), min_size=2, max_size=2))
def test_commands_always_within_limits_and_joint_safe(frame, phase, support, u):
    u = u[:1] if phase == "DS" else u
    out = ctl.control(frame, GaitPhase(phase, support), u)
    assert out.shape == (4,) and np.all(np.abs(out) <= R.u_max)
    lo, hi = joint_limits(R)
    assert not np.any((frame.theta <= lo) & (out < 0)) and not np.any((frame.theta >= hi) & (out > 0))


def test_commands_at_a_joint_limit_never_push_further():
    lo, hi = joint_limits(R)
    theta = np.array([lo[0], hi[1], 60 * DEG, 10 * DEG])
    z = np.zeros(4)
    frame = SensorFrame(t=0.0, theta_act=theta, theta_spr=z, theta_act_dot=z, theta_spr_dot=z,
                        theta_T=0.0, theta_T_dot=0.0, F_foot=np.array([50.0, 50.0]))
    # swing = left; u = (phi_dot, psi_dot) = (-3, +3): theta1_dot = 0, theta2_dot = -6 -> allowed;
    # u = (+3, +3): theta1_dot = -6 (beyond theta1_min: zeroed), theta2_dot = 0
    out = ctl.control(frame, GaitPhase("SS", RIGHT), [3.0, 3.0])
    assert out[0] == 0.0 and out[1] == pytest.approx(0.0)
    out = ctl.control(frame, GaitPhase("SS", RIGHT), [-5.0, -5.0])
    # theta1_dot = +10 -> clipped to +6 (back inside); theta2_dot = 0
    assert out[0] == pytest.approx(6.0) and out[1] == pytest.approx(0.0)


def test_gains_validate():
    with pytest.raises(ValueError):
        ctl.HoldGains(K_torso=-1.0)
    with pytest.raises(ValueError):
        ctl.HoldGains(length_hold="spring")


@given(frames, st.sampled_from(["DS", "SS"]), st.sampled_from([LEFT, RIGHT]),
       st.lists(st.floats(-5, 5), min_size=2, max_size=2))
def test_passing_the_measurements_in_changes_nothing(frame, phase, support, u):
    u = u[:1] if phase == "DS" else u
    gp = GaitPhase(phase, support)
    assert np.array_equal(ctl.control(frame, gp, u, measured=measure(frame, support)),
                          ctl.control(frame, gp, u))


@given(frames, st.sampled_from(["DS", "SS"]), st.sampled_from([LEFT, RIGHT]),
       st.lists(st.floats(-50, 50), min_size=2, max_size=2))
def test_command_returns_the_task_control_its_clamped_actuator_commands_amount_to(frame, phase, support, u):
    """The control a transition records is what went out: Eq. (34)-(35) rates of the clamped
    commands, the planner's u itself wherever the clamp left it alone."""
    u = np.array(u[:1] if phase == "DS" else u)
    gp = GaitPhase(phase, support)
    out = ctl.command(frame, gp, u)
    np.testing.assert_array_equal(out.actuators, ctl.control(frame, gp, u))
    leg = support if phase == "DS" else 1 - support
    twin = kinematics.task_rates_from_local(*out.actuators[2 * leg: 2 * leg + 2])
    np.testing.assert_allclose(out.u, twin[:u.size], atol=1e-12)
    raw = ctl.actuator_velocities(ctl.task_command(gp, measure(frame, support), u,
                                                   phi_act=ctl.actuator_inner_angles(frame)), support)
    if np.array_equal(raw[2 * leg: 2 * leg + 2], out.actuators[2 * leg: 2 * leg + 2]):
        np.testing.assert_allclose(out.u, u, atol=1e-9)  # the clamp left this leg alone
