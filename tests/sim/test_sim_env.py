"""WalkerEnv: reset/settle, standing, limp fall, foot force thresholds, the one clamp, termination
(issue 3, items 2, 3 and 5)."""

import math

import numpy as np
import pytest

from eed import states
from eed.actuation import CommandError
from eed.kinematics import local_rates_from_task, task_from_local
from eed.observation import LEFT, RIGHT, SensorFrame
from eed.params import DEG, GaitParams, RobotParams, TerminationParams
from eed.sim.demo import retraction_command, stand_then_retract
from eed.sim.env import InitialPose, WalkerEnv, termination_reason
from eed.sim.robot import ReplicaParams

R = RobotParams()
G = GaitParams()
MG = R.m * R.g
EXTRAS = {"E_potential", "E_kinetic", "hip_pos", "hip_vel", "foot_pos", "P_z_true", "distance",
          "qpos", "qvel"}


@pytest.fixture(scope="module")
def env():
    return WalkerEnv()


def _vertical_forces(env):
    return -env.data.sensordata[env.ix.foot_sensor][:, 2]


def test_reset_returns_a_settled_double_support_frame(env):
    f = env.reset(0)
    assert isinstance(f, SensorFrame) and f.t == 0.0
    assert set(f.extras) == EXTRAS
    assert np.all(f.F_foot > 40.0)                       # both feet loaded after settling
    assert f.extras["E_kinetic"] < 1e-3                  # at rest
    assert abs(f.theta_T) < 0.5 * DEG
    # intvelocity setpoints were set to the rotor angles (they reset to 0 otherwise, walking notes):
    # after settling the rotors sit within the servo's static error tau / kp (< 10 N m / 800) of them
    err = np.abs(env.data.act - f.theta_act)
    assert np.max(err) < 10.0 / env.replica.servo_kp
    assert np.allclose(env.data.act, InitialPose().joint_angles(R))
    phi, psi = task_from_local(f.theta[[0, 2]], f.theta[[1, 3]])
    psi_w = psi + f.theta_T
    assert np.degrees(psi_w) == pytest.approx([14.0, -14.0], abs=1.5)   # left rear, right front
    assert np.all(np.degrees(phi) > 14.0) and np.all(np.degrees(phi) < 17.0)  # springs compressed


def test_standing_holds_and_foot_forces_sum_to_mg(env):
    env.reset(0)
    for _ in range(80):                                   # 2 s of zero commands
        f = env.step(np.zeros(4))
    assert _vertical_forces(env).sum() == pytest.approx(MG, rel=0.02)
    assert f.F_foot.sum() == pytest.approx(MG, rel=0.02)  # magnitudes include the small friction
    assert f.extras["P_z_true"] > 0.46
    assert abs(f.theta_T) < 0.5 * DEG
    assert abs(f.extras["distance"]) < 1e-3
    assert f.t == pytest.approx(2.0)


def test_retracted_foot_reads_below_5N_and_support_foot_above_20N(env):
    env.reset(0)
    u = retraction_command(RIGHT, 6.0)
    forces = []
    for _ in range(4):                                    # 0.1 s at 6 rad/s on phi
        forces.append(env.step(u).F_foot.copy())
    forces = np.array(forces)
    assert forces[-1, RIGHT] < G.F_liftoff                # unloaded within 0.1 s (5 N, Sec. IV-C1)
    assert np.all(forces[:, LEFT] > G.F_touchdown)        # loaded foot reads > 20 N
    assert np.all(forces[-2:, RIGHT] == 0.0)              # a lifted foot reads exactly 0


def test_limp_robot_falls_within_one_second():
    env = WalkerEnv(limp=False)
    env.reset(0)
    env.set_actuation(False)
    reason, t = None, 0.0
    while reason is None and t < 1.0:
        f = env.step(np.zeros(4))
        reason, t = env.termination(f), f.t
    assert reason == "fall" and t < 1.0
    assert f.extras["P_z_true"] <= TerminationParams().P_z_fall


def test_limp_option_at_construction():
    env = WalkerEnv(limp=True)
    assert not env.actuated and np.all(env.model.actuator_gainprm == 0.0)
    env.set_actuation(True)
    assert env.model.actuator_gainprm[0, 0] == env.replica.servo_kp


def test_a_10_rad_s_command_moves_the_rotor_no_faster_than_6_rad_s(env):
    """The servo setpoint moves at exactly 6 rad/s; the rotor follows it within the servo's
    tracking error (instantaneous rates overshoot transiently, ~6.9 rad/s measured), so over n
    steps it moves at most 6 n dt plus the initial setpoint error (< 0.0125 rad, see above)."""
    env.reset(0)
    before = env.frame.theta_act.copy()
    act0 = env.data.act.copy()
    for n in range(1, 5):
        env.step([10.0, 10.0, 0.0, 0.0])
        moved = np.abs(env.frame.theta_act[:2] - before[:2])
        assert np.all(moved <= 6.0 * n * R.dt + 0.0125)
        assert np.allclose(np.abs(env.data.act[:2] - act0[:2]), 6.0 * n * R.dt)   # setpoint at 6 rad/s
    assert np.all(moved > 0.8 * 6.0 * 4 * R.dt)          # and it does move, at about 6 rad/s
    assert np.all(env.data.ctrl[:2] == [6.0, 6.0])


def test_non_finite_or_misshaped_commands_raise(env):
    env.reset(0)
    for bad in ([np.nan, 0, 0, 0], [0, np.inf, 0, 0], [0, 0, 0, -np.inf]):
        with pytest.raises(CommandError):
            env.step(bad)
    with pytest.raises(CommandError):
        env.step([0.0, 0.0, 0.0])
    with pytest.raises(RuntimeError, match="reset"):
        WalkerEnv().step(np.zeros(4))


def test_joint_limit_command_is_zeroed_by_the_one_clamp(env):
    """Drive theta1 (right) onto its lower hardware limit; once there, a command further out is not
    passed on (ctrl = 0) while a command back in is."""
    env.reset(0)
    u = np.array([0.0, 0.0, -6.0, -6.0])
    for _ in range(40):
        f = env.step(u)
        if f.theta[2] <= R.theta1_min:
            break
    assert f.theta[2] <= R.theta1_min
    env.step(u)
    assert env.data.ctrl[2] == 0.0 and env.data.ctrl[3] == -6.0
    env.step([0.0, 0.0, 2.0, 0.0])
    assert env.data.ctrl[2] == 2.0


def test_deterministic_for_a_seed():
    def run():
        e = WalkerEnv()
        e.reset(3)
        u = retraction_command(LEFT, -2.0) + retraction_command(RIGHT, 3.0)
        return np.concatenate([e.step(u).extras["qpos"] for _ in range(10)])
    assert np.array_equal(run(), run())


def test_initial_speed_moves_the_hip_with_the_feet_at_rest(env):
    f = env.reset(0, initial_speed=0.5)
    assert f.extras["hip_vel"][0] == pytest.approx(0.5, abs=1e-9)
    import mujoco
    jac = np.zeros((3, env.model.nv))
    for leg in ("left", "right"):
        mujoco.mj_jacSite(env.model, env.data, jac, None, env.model.site(f"foot_{leg}").id)
        assert np.max(np.abs(jac @ env.data.qvel)) < 1e-9
    f = env.step(np.zeros(4))
    assert f.extras["distance"] > 0.005


def test_support_leg_estimates_match_the_true_hip_in_standing(env):
    """Table I: CoM ~ hip, from the support leg; P_z above the support foot's centre."""
    f = env.reset(0)
    m = states.measure(f, LEFT)
    hip, foot = f.extras["hip_pos"], f.extras["foot_pos"][LEFT]
    assert m.P_z == pytest.approx(hip[1] - foot[1], abs=1e-4)
    # the estimate assumes the support foot at rest; the ball foot's centre rolls with the shin, so
    # estimate + foot-centre velocity = true hip velocity (exactly)
    import mujoco
    jac = np.zeros((3, env.model.nv))
    mujoco.mj_jacSite(env.model, env.data, jac, None, env.model.site("foot_left").id)
    v_foot = (jac @ env.data.qvel)[[0, 2]]
    assert m.P_x_dot + v_foot[0] == pytest.approx(f.extras["hip_vel"][0], abs=1e-9)
    assert m.P_z_dot + v_foot[1] == pytest.approx(f.extras["hip_vel"][1], abs=1e-9)


def test_termination_conditions_of_sec_IIID():
    p = TerminationParams()
    assert termination_reason(1.0, 0.46, 0.4, p) is None
    assert termination_reason(1.0, 0.35, 0.4, p) == "fall"
    assert termination_reason(1.0, 0.46, -0.75, p) == "back"
    assert termination_reason(20.0, 0.46, 0.4, p) == "target"
    assert termination_reason(19.99, 0.46, 0.4, p) is None
    with pytest.raises(ValueError):
        termination_reason(math.nan, 0.46, 0.4, p)


def test_env_termination_uses_support_leg_estimates_when_given(env):
    f = env.reset(0)
    assert env.termination(f) is None
    assert env.termination(f, P_z=0.3) == "fall"
    assert env.termination(f, P_x_dot=-1.0) == "back"
    short = WalkerEnv(termination=TerminationParams(target_distance=0.01))
    short.reset(0, initial_speed=0.6)
    reasons = [short.termination(short.step(np.zeros(4))) for _ in range(4)]
    assert "target" in reasons


def test_demo_lifts_the_leg_and_the_robot_tips_over():
    frames = stand_then_retract(t_stand=0.25, t_after=0.6)
    phi_r = [task_from_local(f.theta[2], f.theta[3])[0] for f in frames]
    assert max(phi_r) > 37 * DEG
    assert frames[12].F_foot[RIGHT] < 5.0
    assert frames[-1].extras["P_z_true"] < TerminationParams().P_z_fall


def test_task_space_velocity_commands_reach_the_rotors(env):
    env.reset(0)
    a, b = local_rates_from_task(2.0, 0.0)
    f = env.step([0.0, 0.0, a, b])
    f = env.step([0.0, 0.0, a, b])
    assert f.theta_act_dot[2] == pytest.approx(a, rel=0.15)
    assert f.theta_act_dot[3] == pytest.approx(b, rel=0.15)


def test_knee_stop_holds_against_a_full_kick(env):
    """phi_dot = -6 rad/s on the loaded rear leg for 0.5 s: phi stays at the knee stop (3 deg)."""
    env.reset(0)
    phis = [task_from_local(*env.step(retraction_command(LEFT, -6.0)).theta[:2])[0] for _ in range(20)]
    assert min(phis) > R.phi_stop - 0.2 * DEG
    assert min(phis) < R.phi_stop + 0.5 * DEG              # and the kick does reach the stop


def test_hardware_limit_on_theta1_holds(env):
    """Both right actuators at -6 rad/s for 1 s: theta1 stops at 36.5 deg (stiff tendon limit, the
    clamp and the servo's setpoint range), within 0.2 deg."""
    env.reset(0)
    u = np.array([0.0, 0.0, -6.0, -6.0])
    th = [env.step(u).theta[2] for _ in range(40)]
    assert min(th) > R.theta1_min - 0.2 * DEG
    assert min(th) < R.theta1_min + 0.5 * DEG


def _bounce_damping_ratio(spring_damping: float) -> tuple[float, float]:
    """Standing robot, torso kicked down at 0.3 m/s, Coulomb friction off: (frequency in Hz,
    damping ratio from the logarithmic decrement of the first two troughs of the hip height)."""
    import mujoco
    rep = ReplicaParams(spring_damping=spring_damping, spring_frictionloss=0.0, knee_frictionloss=0.0,
                        rotor_frictionloss=0.0)
    env = WalkerEnv(replica=rep)
    env.reset(0)
    env.data.qvel[1] = -0.3
    z = np.empty(400)
    for k in range(400):
        mujoco.mj_step(env.model, env.data)
        z[k] = env.data.qpos[1]
    z -= z[-50:].mean()
    troughs = [i for i in range(1, 399) if z[i] < z[i - 1] and z[i] <= z[i + 1] and z[i] < 0][:2]
    delta = math.log(z[troughs[0]] / z[troughs[1]])
    return 1.0 / ((troughs[1] - troughs[0]) * env.replica.timestep), delta / math.hypot(2 * math.pi, delta)


def test_standing_bounce_mode_has_the_designed_damping():
    """The default spring damping was chosen for zeta = 0.2 of one stance leg's radial mode
    (6.8 Hz). Standing on both legs, the vertical bounce measures 6.9 Hz and zeta 0.26 (knee and
    rotor damping add to the springs'); the walking notes' 0.3 N m s/rad gives only ~0.08."""
    f, zeta = _bounce_damping_ratio(ReplicaParams().spring_damping)
    assert 6.0 < f < 8.0
    assert 0.15 < zeta < 0.35
    _, zeta_light = _bounce_damping_ratio(0.3)
    assert zeta_light < 0.5 * zeta


def test_foot_force_sensor_equals_the_contact_forces(env):
    """The contact sensor (found force, netforce) equals the sum of mj_contactForce per foot,
    in stance and with one foot lifted (mujoco-model.md: they agreed to 0.1 N)."""
    import mujoco
    env.reset(0)
    for u in (np.zeros(4), retraction_command(RIGHT, 6.0), retraction_command(RIGHT, 6.0)):
        f = env.step(u)
        m, d = env.model, env.data
        total = np.zeros((2, 3))
        for i in range(d.ncon):
            c = d.contact[i]
            fr = np.zeros(6)
            mujoco.mj_contactForce(m, d, i, fr)
            world = c.frame.reshape(3, 3).T @ fr[:3]
            for leg, name in enumerate(("left", "right")):
                if m.geom(c.geom1).name == f"foot_{name}" or m.geom(c.geom2).name == f"foot_{name}":
                    total[leg] += world
        assert f.F_foot == pytest.approx(np.linalg.norm(total, axis=1), abs=0.1)
