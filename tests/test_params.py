"""Parameters: every field documented; the paper's numbers; Eq. (19)."""

import dataclasses
import math

import pytest

from eed import energy
from eed.params import DEG, GaitParams, PlannerParams, RobotParams, TerminationParams, describe

GROUPS = (RobotParams, GaitParams, PlannerParams, TerminationParams)


@pytest.mark.parametrize("cls", GROUPS)
def test_every_field_has_symbol_unit_and_source(cls):
    rows = describe(cls())
    assert len(rows) == len(dataclasses.fields(cls)) > 0
    for row in rows:
        for key in ("symbol", "unit", "source"):
            assert isinstance(row.get(key), str) and row[key].strip(), (cls.__name__, row["name"], key)


@pytest.mark.parametrize("cls", GROUPS)
def test_parameters_are_frozen(cls):
    p = cls()
    name = dataclasses.fields(cls)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(p, name, 0)


def test_paper_values():
    r, g, p = RobotParams(), GaitParams(), PlannerParams()
    assert r.m == 11.25 and r.l_thigh == r.l_shin == r.l_rod == 0.25
    assert r.l_lever == r.l_knee == 0.0705 and r.k_thigh == r.k_lever == 150.0
    assert math.isclose(r.theta_knee, 110 * DEG) and r.u_max == 6.0 and r.dt == 0.025
    assert math.isclose(g.phi_min, 14 * DEG) and math.isclose(g.phi_max, 37 * DEG)
    assert math.isclose(g.theta_stride, 28 * DEG) and g.v_p == 0.4
    assert (g.F_liftoff, g.F_touchdown) == (5.0, 20.0)
    assert (p.H, p.delta_sim, p.delta_hw, p.alpha) == (3, 1.2, 0.6, 40.0)


def test_target_energy_eq19():
    # Eq. (19): 54.426 J printed; with g = 9.81 we get 54.442 J (deviation D2): within 0.02 J.
    E_star = energy.target_energy()
    assert abs(E_star - 54.43) <= 0.02
    assert math.isclose(energy.stance_length(), 0.5 * math.cos(14 * DEG))
    # g = 9.80665 (standard gravity) gives 54.424 J, the design note's value.
    import dataclasses as dc
    assert abs(energy.target_energy(dc.replace(RobotParams(), g=9.80665)) - 54.4243) < 1e-3


def test_with_speed_rejects_bad_values():
    assert GaitParams().with_speed(0.7).v_p == 0.7
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            GaitParams().with_speed(bad)
