"""The simulated geometry is Appendix A's, exactly (Eq. 33-38): foot, knee, parallelogram, L, phi.

Random poses are written into MuJoCo's state; the frame's measured theta1, theta2 (actuator +
spring, Eq. 38) and pitch must predict the simulated foot through :mod:`eed.kinematics`."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed import kinematics as K
from eed.params import DEG, RobotParams
from eed.sim.demo import stand_then_retract
from eed.sim.env import WalkerEnv

R = RobotParams()
ENV = WalkerEnv()
SUB_MM = 1e-4  # m; the construction is exact, so the bound is far below the sub-millimetre

angle = st.floats(min_value=-0.3, max_value=0.3, allow_nan=False)
pose = st.tuples(
    st.floats(R.theta1_min, R.theta1_max), st.floats(R.theta1_min, R.theta1_max),   # rotors theta1 L, R
    st.floats(R.theta2_min, R.theta2_max), st.floats(R.theta2_min, R.theta2_max),   # rotors theta2 L, R
    angle, angle,                                                                    # thigh springs
    st.floats(2 * R.phi_stop, 2 * 78 * DEG), st.floats(2 * R.phi_stop, 2 * 78 * DEG),  # knees = 2 phi
    st.floats(-40 * DEG, 40 * DEG), st.floats(-5.0, 5.0), st.floats(0.2, 1.0),        # pitch, x, z
)


def _set_pose(p):
    a1l, a1r, a2l, a2r, s1l, s1r, kl, kr, pitch, x, z = p
    d, ix = ENV.data, ENV.ix
    d.qpos[:] = 0.0
    d.qpos[[0, 1, 2]] = x, z, pitch
    d.qpos[ix.act_q] = a1l, a2l, a1r, a2r
    d.qpos[ix.spr_q] = s1l, s1r
    d.qpos[ix.knee_q] = kl, kr
    d.qvel[:] = 0.0
    return ENV.observe()


def _site(name):
    s = ENV.data.site_xpos[ENV.model.site(name).id]
    return np.array([s[0], s[2]])


@given(pose)
def test_simulated_foot_is_the_kinematics_foot(p):
    f = _set_pose(p)
    hip = f.extras["hip_pos"]
    th = f.theta
    predicted = K.foot_position_world(hip, th[[0, 2]], th[[1, 3]], f.theta_T, R)
    assert np.max(np.abs(predicted - f.extras["foot_pos"])) < SUB_MM
    assert np.max(np.abs(predicted - np.array([_site("foot_left"), _site("foot_right")]))) < SUB_MM


@given(pose)
def test_parallelogram_closes_and_task_space_matches(p):
    f = _set_pose(p)
    hip = f.extras["hip_pos"]
    for leg, name in enumerate(("left", "right")):
        t1, t2 = f.theta[2 * leg:2 * leg + 2]
        pts = K.leg_points(t1, t2, R)
        world = {k: hip + K.rotate_torso_to_world(v, f.theta_T) for k, v in pts.items()}
        assert np.max(np.abs(world["knee"] - _site(f"knee_{name}"))) < SUB_MM
        # knee link end (rigid with the shin) = rod end = lever tip + l_rod u(theta1)
        assert np.max(np.abs(world["rod_end"] - _site(f"rod_end_{name}"))) < SUB_MM
        phi, psi = K.task_from_local(t1, t2, R.theta_knee)
        assert ENV.data.qpos[ENV.ix.knee_q[leg]] == pytest.approx(2 * phi, abs=1e-12)   # Eq. (34)
        foot = _site(f"foot_{name}")
        L = np.linalg.norm(foot - hip)
        assert L == pytest.approx(K.leg_length(phi, R.l_leg), abs=SUB_MM)                  # Eq. (36)
        psi_w = K.world_orientation(psi, f.theta_T)                                        # Eq. (33)
        assert np.max(np.abs(hip - foot - K.hip_relative_to_foot(L, psi_w))) < SUB_MM


@given(pose, st.lists(st.floats(-3.0, 3.0), min_size=11, max_size=11))
def test_measured_rates_are_the_time_derivative_of_the_kinematics(p, qvel):
    """Eq. (38) for rates and the foot velocity: J(theta) theta_dot from the frame = MuJoCo's."""
    import mujoco
    f0 = _set_pose(p)
    ENV.data.qvel[:] = qvel
    f = ENV.observe()
    jac = np.zeros((3, ENV.model.nv))
    eps = 1e-6
    for leg, name in enumerate(("left", "right")):
        mujoco.mj_jacSite(ENV.model, ENV.data, jac, None, ENV.model.site(f"foot_{name}").id)
        v_sim = (jac @ ENV.data.qvel)[[0, 2]]
        sl = slice(2 * leg, 2 * leg + 2)

        def foot(s):
            th = f.theta[sl] + s * f.theta_dot[sl]
            hip = f.extras["hip_pos"] + s * f.extras["hip_vel"]
            return K.foot_position_world(hip, th[0], th[1], f.theta_T + s * f.theta_T_dot, R)
        v_kin = (foot(eps) - foot(-eps)) / (2 * eps)
        assert np.max(np.abs(v_kin - v_sim)) < 1e-5
    assert np.allclose(f.theta, f0.theta)


def test_foot_follows_the_kinematics_during_a_simulated_motion():
    """Dynamic poses (stance, retraction, fall): every 40 Hz frame, sub-millimetre."""
    frames = stand_then_retract(WalkerEnv(), t_stand=0.25, t_after=0.5)
    err = [np.max(np.abs(K.foot_position_world(f.extras["hip_pos"], f.theta[[0, 2]], f.theta[[1, 3]],
                                               f.theta_T, R) - f.extras["foot_pos"])) for f in frames]
    assert len(frames) == 35
    assert max(err) < SUB_MM
