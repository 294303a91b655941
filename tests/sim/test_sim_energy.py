"""Energy bookkeeping of the replica (issue 3, item 5).

* Work-energy balance: ``Delta(E_potential + E_kinetic) = W_actuator + W_damping + W_friction +
  W_limit + W_contact`` (:mod:`eed.sim.balance`), stated tolerance 0.01 J per simulated second
  (mujoco-model.md measured ~0.01 J/s for Euler at 1 ms; this replica measures ~1 mJ per run).
* Lumped energies of the paper (Eq. 3, 18) against MuJoCo's own: bounds below, derived where they
  can be and measured otherwise (values in the test docstrings).
"""

import numpy as np
import pytest

from eed import energy, states
from eed.kinematics import local_rates_from_task
from eed.params import RobotParams
from eed.sim.balance import work_energy_balance
from eed.sim.demo import retraction_command, stand_then_retract
from eed.sim.env import WalkerEnv
from eed.sim.robot import ReplicaParams

R = RobotParams()
P = ReplicaParams()
TOL_PER_S = 0.01  # J per simulated second
M_LEGS = 2 * (P.m_thigh + P.m_shin)


def squat(n: int, amplitude: float = 0.6) -> np.ndarray:
    """Both knees bend and extend together at phi_dot = amplitude sin(2 pi t) (1 Hz), psi held."""
    t = np.arange(n) * R.dt
    a, b = local_rates_from_task(amplitude * np.sin(2 * np.pi * t), 0.0)
    return np.stack([a, b, a, b], axis=1)


def test_passive_fall_balance_closes():
    """Servos off: the robot collapses and hits the ground (torso included) in 1 s."""
    env = WalkerEnv()
    env.reset(0)
    b = work_energy_balance(env, np.zeros((40, 4)), limp=True)
    assert b.dE < -30.0                                   # it really fell (~37 J of height lost)
    assert b.work["actuator"] == 0.0
    assert b.work["damping"] < 0.0 and b.work["friction"] < 0.0
    assert abs(b.residual) < TOL_PER_S * b.duration


def test_actuated_balance_closes_standing_squat():
    env = WalkerEnv()
    env.reset(0)
    b = work_energy_balance(env, squat(80))
    assert env.frame.extras["P_z_true"] > 0.4             # still standing after 2 s
    assert abs(b.work["actuator"]) > 0.5                  # the servos did real work
    assert b.work["damping"] < 0.0 and b.work["friction"] < 0.0
    assert abs(b.residual) < TOL_PER_S * b.duration


def test_actuated_balance_closes_with_impacts():
    """Retract a leg at 6 rad/s, tip over, land the leg again and fall: contacts, limits, servos."""
    env = WalkerEnv()
    env.reset(0)
    u = np.zeros((60, 4))
    u[:4] = retraction_command(1, 6.0)
    u[20:26] = retraction_command(1, -4.0)
    b = work_energy_balance(env, u)
    assert abs(b.work["contact"]) > 1.0
    assert abs(b.residual) < TOL_PER_S * b.duration


def test_passive_drop_never_creates_energy():
    """Servos off, dropped 3 cm onto the ground: no spring or contact may add energy, so MuJoCo's
    mechanical energy never exceeds its start value by more than the tolerance."""
    env = WalkerEnv(limp=True)
    env.reset(0)
    env.data.qpos[1] += 0.03
    E = [env.observe().extras["E_potential"] + env.frame.extras["E_kinetic"]]
    for _ in range(30):
        f = env.step(np.zeros(4))
        E.append(f.extras["E_potential"] + f.extras["E_kinetic"])
    assert max(E) - E[0] < TOL_PER_S * 0.75
    assert E[-1] < E[0] - 3.0                             # the 3 cm drop and the collapse dissipate


def _lumped(f):
    """Eq. (3) with the hip as the CoM: E_g = m g z_hip, 0.5 m |v_hip|^2, E_S = sum 0.5 k theta_spr^2."""
    v = f.extras["hip_vel"]
    return (energy.gravitational_energy(f.extras["hip_pos"][1]), float(energy.kinetic_energy(v).sum()),
            float(energy.elastic_energy(f.theta_spr, np.array(R.spring_constants))))


def _frames_until_fall(frames):
    return [f for f in frames if f.extras["P_z_true"] > 0.35]


def test_lumped_potential_energy_is_mujocos_within_the_leg_mass_bound():
    """E_potential(MuJoCo) - (m g z_hip + E_S) = g sum_legs m_i (z_i - z_hip): the legs hang below
    the hip, so it lies in [-g m_legs l_leg, 0] = [-3.43, 0] J. Measured: -1.49 J standing,
    up to -0.94 J with a leg retracted."""
    frames = _frames_until_fall(stand_then_retract(WalkerEnv(), t_stand=0.25, t_after=0.3))
    d = np.array([f.extras["E_potential"] - (_lumped(f)[0] + _lumped(f)[2]) for f in frames])
    assert np.all(d <= 0.0) and np.all(d >= -R.g * M_LEGS * R.l_leg)
    assert d[0] == pytest.approx(-1.49, abs=0.05)
    assert d.max() - d.min() > 0.3                        # lifting the leg moves its mass up


def test_lumped_kinetic_energy_bound():
    """E_kinetic(MuJoCo) >= 0.5 m_torso v_hip^2 (torso CoM at the hip), so the lumped 0.5 m v_hip^2
    over-counts by at most 0.5 m_legs v_hip^2; it under-counts the legs' and rotors' motion:
    measured <= 0.01 J in a slow squat and up to 0.61 J during a 6 rad/s leg retraction."""
    frames = _frames_until_fall(stand_then_retract(WalkerEnv(), t_stand=0.25, t_after=0.3))
    for f in frames:
        Ek = _lumped(f)[1]
        assert f.extras["E_kinetic"] - Ek >= -M_LEGS / R.m * Ek - 1e-12
    gap = max(f.extras["E_kinetic"] - _lumped(f)[1] for f in frames)
    assert 0.3 < gap < 1.0


def test_energy_state_from_observations_tracks_mujocos_energy():
    """The energy state's total E_g + E_R + |E_T| + E_S of Eq. (18) (from the support leg, the
    more loaded foot) differs from MuJoCo's total by an offset (E_g is measured from the support
    foot's centre, m g r_foot = 2.2 J, minus the legs' 1.49 J); its *change* tracks MuJoCo's.
    Measured: offset 0.70 J at rest; drift from it 0.13 J in a 2 s squat, 1.14 J in a retraction
    (the swing leg's own energy, which the lumped model ignores)."""
    def offsets(frames):
        out = []
        for f in frames:
            m = states.measure(f, int(np.argmax(f.F_foot)))
            out.append(f.extras["E_potential"] + f.extras["E_kinetic"] - (m.E[0] + m.E[1] + abs(m.E[2]) + m.E[3]))
        return np.array(out)

    env = WalkerEnv()
    frames = [env.reset(0)] + [env.step(u) for u in squat(80)]
    o = offsets(frames)
    assert o[0] == pytest.approx(R.m * R.g * P.foot_radius - 1.49, abs=0.05)
    assert np.max(np.abs(o - o[0])) < 0.25
    o = offsets(_frames_until_fall(stand_then_retract(WalkerEnv(), t_stand=0.25, t_after=0.3)))
    assert np.max(np.abs(o - o[0])) < 1.5
