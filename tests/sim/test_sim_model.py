"""The replica's MJCF: structure, units, masses and every parameter's documentation (issue 3, item 1)."""

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from eed.params import DEG, RobotParams
from eed.sim.robot import (SPRING_DAMPING_RATIO, ReplicaParams, leg_mode_damping_ratio, replica_mjcf,
                           spring_damping_for_ratio)

R = RobotParams()
P = ReplicaParams()


def tendon(model, name, attr):
    """``model.tendon_<attr>`` of the named tendon (mujoco 4 has no tendon attribute views)."""
    return getattr(model, f"tendon_{attr}")[model.tendon(name).id]


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_string(replica_mjcf(R, P))


def test_every_replica_parameter_has_symbol_unit_and_reason():
    for f in dataclasses.fields(ReplicaParams):
        for key in ("symbol", "unit", "source"):
            assert f.metadata.get(key), f"ReplicaParams.{f.name} lacks {key}"
        assert len(f.metadata["source"]) > 15, f"ReplicaParams.{f.name}: the reason is too short"


def test_total_mass_is_m_and_the_legs_are_light(model):
    assert model.body_mass.sum() == pytest.approx(R.m, abs=1e-9)
    torso = model.body_mass[model.body("torso").id]
    assert torso / R.m > 0.93


def test_dofs_joint_order_and_actuators(model):
    assert (model.nq, model.nv, model.nu, model.na) == (11, 11, 4, 4)
    names = [model.actuator(i).name for i in range(model.nu)]
    assert names == ["theta1_left", "theta2_left", "theta1_right", "theta2_right"]
    for i, n in enumerate(names):
        joint = model.joint(model.actuator_trnid[i, 0]).name
        assert joint == n.replace("_", "_act_", 1)
        assert model.actuator_ctrlrange[i].tolist() == [-R.u_max, R.u_max]
        assert model.actuator_forcerange[i].tolist() == [-P.torque_limit, P.torque_limit]


def test_units_are_radians_and_limits_are_the_hardware_limits(model):
    """Pitfall 1 of mujoco-model.md: angle="degree" would convert joint ranges but not tendon ranges."""
    tk = R.theta_knee
    assert tendon(model, "theta1_left", "range").tolist() == pytest.approx([R.theta1_min, R.theta1_max])
    assert tendon(model, "theta2_right", "range").tolist() == pytest.approx([R.theta2_min + tk, R.theta2_max + tk])
    assert model.joint("knee_left").range.tolist() == pytest.approx([2 * R.phi_stop, 2 * P.phi_max_stop])
    lo, hi = model.actuator_actrange[1]
    assert (lo, hi) == pytest.approx((R.theta2_min, R.theta2_max))
    assert model.actuator_actrange[0, 1] == pytest.approx(143.5 * DEG)


def test_springs_are_150_nm_per_rad_with_the_chosen_damping(model):
    for leg in ("left", "right"):
        j = model.joint(f"theta1_spr_{leg}")
        assert model.jnt_stiffness[j.id] == R.k_thigh == 150.0
        assert model.dof_damping[j.dofadr[0]] == P.spring_damping
        name = f"lever_spring_{leg}"
        assert tendon(model, name, "stiffness") == R.k_lever == 150.0
        assert tendon(model, name, "damping") == P.spring_damping
        assert tendon(model, name, "lengthspring")[0] == pytest.approx(R.theta_knee)


def test_energy_flag_timestep_and_substeps(model):
    assert model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_ENERGY
    assert model.opt.timestep == 0.001
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert P.n_substeps(R) == 25


def test_spring_damping_default_is_the_stance_mode_damping_ratio():
    """Default damping = a damping ratio of 0.2 of the support leg's radial mode at phi = 14 deg:
    c = zeta a sqrt(2 k m), a = l_leg sin(14 deg) = 0.12096 m (hand calculation: 1.405 N m s/rad)."""
    a = 0.5 * math.sin(14 * DEG)
    assert spring_damping_for_ratio(0.2) == pytest.approx(0.2 * a * math.sqrt(2 * 150 * 11.25), rel=1e-12)
    assert P.spring_damping == pytest.approx(1.405, abs=1e-3)
    assert leg_mode_damping_ratio(P.spring_damping) == pytest.approx(SPRING_DAMPING_RATIO, abs=1e-3)
    # the walking notes' values in this measure
    assert [round(leg_mode_damping_ratio(c), 2) for c in (0.3, 1.0, 1.5, 3.0)] == [0.04, 0.14, 0.21, 0.43]


def test_radial_mode_frequency_matches_the_design_note():
    """k_r = 2 k / a^2 ~ 20.5 kN/m at phi = 14 deg -> ~6.8 Hz with m on the leg (geometry note)."""
    a = 0.5 * math.sin(14 * DEG)
    k_r = 2 * 150 / a**2
    assert k_r == pytest.approx(20.5e3, rel=0.01)
    assert math.sqrt(k_r / R.m) / (2 * math.pi) == pytest.approx(6.8, abs=0.05)


def test_bad_parameters_are_rejected():
    with pytest.raises(ValueError, match="m_thigh"):
        ReplicaParams(m_thigh=-1.0)
    with pytest.raises(ValueError, match="spring_damping"):
        ReplicaParams(spring_damping=float("nan"))
    with pytest.raises(ValueError, match="integrator"):
        ReplicaParams(integrator="leapfrog")
    with pytest.raises(ValueError, match="multiple"):
        ReplicaParams(timestep=0.0007).n_substeps(R)
    with pytest.raises(ValueError, match="heavier"):
        ReplicaParams(m_thigh=3.0, m_shin=3.0).torso_mass(R)
    with pytest.raises(ValueError):
        spring_damping_for_ratio(-0.1)


def test_parameters_reach_the_model():
    rep = ReplicaParams(spring_damping=3.0, foot_friction=0.6, servo_kp=400.0)
    m = mujoco.MjModel.from_xml_string(replica_mjcf(R, rep))
    assert tendon(m, "lever_spring_left", "damping") == 3.0
    assert m.geom("foot_right").friction[0] == 0.6
    assert m.actuator_gainprm[0, 0] == 400.0
    assert np.all(m.actuator_biasprm[:, 1] == -400.0)
