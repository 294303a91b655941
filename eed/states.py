"""State formulations as named vectors: Eq. (6), (7), (16)-(18), (31), (32).

Every formulation is built from the same :class:`Measurements` of the robot, which
:func:`measure` derives from one :class:`eed.observation.SensorFrame` and the index of the support
leg. Each state class knows its field names (the paper's symbols), its dimension and its vector:

* :class:`EnergyState`, Eq. (16)-(18), 9-D: ``[phi_swg, psi_swg, phi_sup, psi_sup, theta_T,
  E_g, E_R, E_T (signed), E_S]`` -- "ours";
* :class:`TDE2State`, Eq. (32), 13-D: ``[Theta, theta_T, Theta_dot, E]``;
* :class:`StandardState`, Eq. (31), 16-D: ``[Theta, theta_T, Theta_dot, P_z, P_R_dot, P_T_dot, Theta_S]``;
* :func:`point_mass_energy_state` / :func:`point_mass_standard_state`, Eq. (6) / (7), for the
  simplified k-actuator point-mass system of Sec. III-A, which shows the ``2k - 1`` reduction.

The CoM is approximated by the hip and obtained from the support leg (Table I): its height is
``P_z = L_sup cos psi^w_sup`` above the support foot's centre, its velocity the derivative of that
leg's kinematics (foot at rest).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from eed import energy, kinematics
from eed.observation import SensorFrame, leg_slice
from eed.params import RobotParams

_R = RobotParams()


@dataclass(frozen=True)
class LegMeasurement:
    """One leg in task and world space (Appendix A)."""

    phi: float        # inner angle, Eq. (34), rad
    psi: float        # orientation relative to the torso, Eq. (35), rad
    phi_dot: float    # rad/s
    psi_dot: float    # rad/s
    psi_w: float      # world orientation, Eq. (33), rad
    L: float          # length, Eq. (36), m
    L_dot: float      # dL/dt (extension positive), m/s
    theta_spr: np.ndarray  # spring deflections (theta1, theta2) of this leg, rad


@dataclass(frozen=True)
class Measurements:
    """Everything the state formulations need, derived from one sensor frame and the support leg."""

    swg: LegMeasurement
    sup: LegMeasurement
    theta_T: float    # torso pitch, rad
    P_z: float        # CoM (hip) height above the support foot's centre, m
    P_x_dot: float    # CoM forward velocity from the support leg, m/s
    P_z_dot: float    # CoM vertical velocity from the support leg, m/s
    P_R_dot: float    # radial CoM rate w.r.t. the support leg (extension positive), m/s
    P_T_dot: float    # tangential CoM rate (forward positive), m/s
    theta_spr: np.ndarray  # all four spring deflections (joint order), rad
    E: np.ndarray     # Eq. (18): [E_g, E_R, sign(P_T_dot) E_T, E_S], J


def measure_leg(frame: SensorFrame, leg: int, robot: RobotParams = _R) -> LegMeasurement:
    """Task- and world-space quantities of one leg from its encoders (Eq. 33-38)."""
    sl = leg_slice(leg)
    theta1, theta2 = frame.theta[sl]
    theta1_dot, theta2_dot = frame.theta_dot[sl]
    phi, psi = kinematics.task_from_local(theta1, theta2, robot.theta_knee)
    phi_dot, psi_dot = kinematics.task_rates_from_local(theta1_dot, theta2_dot)
    return LegMeasurement(
        phi=float(phi), psi=float(psi), phi_dot=float(phi_dot), psi_dot=float(psi_dot),
        psi_w=float(kinematics.world_orientation(psi, frame.theta_T)),
        L=float(kinematics.leg_length(phi, robot.l_leg)),
        L_dot=float(kinematics.leg_extension_rate(phi, phi_dot, robot.l_leg)),
        theta_spr=frame.theta_spr[sl].copy(),
    )


def measure(frame: SensorFrame, support: int, robot: RobotParams = _R) -> Measurements:
    """Derive :class:`Measurements` from a sensor frame, with leg ``support`` as the support leg."""
    sup = measure_leg(frame, support, robot)
    swg = measure_leg(frame, 1 - support, robot)
    psi_w_dot = sup.psi_dot + frame.theta_T_dot
    P_z = float(kinematics.hip_relative_to_foot(sup.L, sup.psi_w)[1])
    P_x_dot, P_z_dot = kinematics.hip_velocity_relative_to_foot(sup.L, sup.L_dot, sup.psi_w, psi_w_dot)
    P_R_dot, P_T_dot = kinematics.radial_tangential_rates(sup.L_dot, sup.L, psi_w_dot)
    E = energy.energy_vector(P_z, P_R_dot, P_T_dot, frame.theta_spr, robot.spring_constants,
                             robot.m, robot.g)
    return Measurements(swg=swg, sup=sup, theta_T=float(frame.theta_T), P_z=P_z,
                        P_x_dot=float(P_x_dot), P_z_dot=float(P_z_dot), P_R_dot=float(P_R_dot),
                        P_T_dot=float(P_T_dot), theta_spr=frame.theta_spr.copy(), E=E)


class NamedState:
    """Base of the state formulations: a frozen dataclass of floats named after the paper's symbols."""

    equation: ClassVar[str] = ""

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def dim(cls) -> int:
        return len(dataclasses.fields(cls))

    @classmethod
    def index(cls, name: str) -> int:
        """Position of the entry ``name`` in the vector (``KeyError`` with the valid names if absent)."""
        names = cls.names()
        if name not in names:
            raise KeyError(f"{cls.__name__} has no entry {name!r}; entries: {names}")
        return names.index(name)

    def to_vector(self) -> np.ndarray:
        return np.array([getattr(self, n) for n in self.names()], dtype=float)

    @classmethod
    def from_vector(cls, x) -> "NamedState":
        x = np.asarray(x, dtype=float)
        if x.shape != (cls.dim(),):
            raise ValueError(f"{cls.__name__} needs a vector of shape ({cls.dim()},), got {x.shape}")
        return cls(*map(float, x))

    @classmethod
    def from_measurements(cls, m: Measurements) -> "NamedState":  # pragma: no cover - abstract
        raise NotImplementedError


def _task_angles(m: Measurements) -> dict[str, float]:
    """Eq. (17): ``Theta = [phi_swg, psi_swg, phi_sup, psi_sup]``."""
    return {"phi_swg": m.swg.phi, "psi_swg": m.swg.psi, "phi_sup": m.sup.phi, "psi_sup": m.sup.psi}


def _task_rates(m: Measurements) -> dict[str, float]:
    """``Theta_dot`` of Eq. (31)-(32), in the order of Eq. (17)."""
    return {"phi_swg_dot": m.swg.phi_dot, "psi_swg_dot": m.swg.psi_dot,
            "phi_sup_dot": m.sup.phi_dot, "psi_sup_dot": m.sup.psi_dot}


def _energies(m: Measurements) -> dict[str, float]:
    """Eq. (18): ``E = [E_g, E_R, sign(P_T_dot) E_T, E_S]``."""
    return dict(zip(("E_g", "E_R", "E_T", "E_S"), map(float, m.E)))


@dataclass(frozen=True)
class EnergyState(NamedState):
    """The 9-D energy state of Eq. (16): ``x = [Theta, theta_T, E]`` ("ours").

    ``E_T`` holds the *signed* tangential energy of Eq. (18)."""

    equation: ClassVar[str] = "Eq. (16)-(18)"
    phi_swg: float
    psi_swg: float
    phi_sup: float
    psi_sup: float
    theta_T: float
    E_g: float
    E_R: float
    E_T: float
    E_S: float

    @classmethod
    def from_measurements(cls, m: Measurements) -> "EnergyState":
        return cls(**_task_angles(m), theta_T=m.theta_T, **_energies(m))


@dataclass(frozen=True)
class TDE2State(NamedState):
    """The 13-D TDE2 state of Eq. (32): ``x = [Theta, theta_T, Theta_dot, E]``."""

    equation: ClassVar[str] = "Eq. (32)"
    phi_swg: float
    psi_swg: float
    phi_sup: float
    psi_sup: float
    theta_T: float
    phi_swg_dot: float
    psi_swg_dot: float
    phi_sup_dot: float
    psi_sup_dot: float
    E_g: float
    E_R: float
    E_T: float
    E_S: float

    @classmethod
    def from_measurements(cls, m: Measurements) -> "TDE2State":
        return cls(**_task_angles(m), theta_T=m.theta_T, **_task_rates(m), **_energies(m))


@dataclass(frozen=True)
class StandardState(NamedState):
    """The 16-D standard state of Eq. (31):
    ``x = [Theta, theta_T, Theta_dot, P_z, P_R_dot, P_T_dot, Theta_S]``; ``Theta_S`` is the four
    spring deflections in joint order (theta1 L, theta2 L, theta1 R, theta2 R)."""

    equation: ClassVar[str] = "Eq. (31)"
    phi_swg: float
    psi_swg: float
    phi_sup: float
    psi_sup: float
    theta_T: float
    phi_swg_dot: float
    psi_swg_dot: float
    phi_sup_dot: float
    psi_sup_dot: float
    P_z: float
    P_R_dot: float
    P_T_dot: float
    theta_spr_1L: float
    theta_spr_2L: float
    theta_spr_1R: float
    theta_spr_2R: float

    @classmethod
    def from_measurements(cls, m: Measurements) -> "StandardState":
        s = m.theta_spr
        return cls(**_task_angles(m), theta_T=m.theta_T, **_task_rates(m), P_z=m.P_z,
                   P_R_dot=m.P_R_dot, P_T_dot=m.P_T_dot, theta_spr_1L=float(s[0]),
                   theta_spr_2L=float(s[1]), theta_spr_1R=float(s[2]), theta_spr_2R=float(s[3]))


STATE_FORMULATIONS: dict[str, type[NamedState]] = {
    "eed": EnergyState,
    "tde2": TDE2State,
    "standard": StandardState,
}
"""The three formulations of Sec. V-A1, by their CLI names."""


def build_state(name: str, frame: SensorFrame, support: int, robot: RobotParams = _R) -> NamedState:
    """The named state ``name`` (``eed``, ``tde2`` or ``standard``) of a sensor frame."""
    if name not in STATE_FORMULATIONS:
        raise KeyError(f"unknown state formulation {name!r}; choose one of {sorted(STATE_FORMULATIONS)}")
    return STATE_FORMULATIONS[name].from_measurements(measure(frame, support, robot))


# --- The point-mass system of Sec. III-A: Eq. (6) vs Eq. (7) ---------------------------------------


def point_mass_energy_state(Theta, h, v, Theta_S, K, m: float = _R.m, g: float = _R.g) -> np.ndarray:
    """Eq. (6): ``x = [Theta, E]`` with E of Eq. (3), dimension ``k + V + 2``."""
    Theta = np.atleast_1d(np.asarray(Theta, dtype=float))
    return np.concatenate([Theta, energy.system_energy(h, np.atleast_1d(v), Theta_S, K, m, g)])


def point_mass_standard_state(Theta, Theta_dot, h, v, Theta_S) -> np.ndarray:
    """Eq. (7): ``x = [Theta, Theta_dot, h, v, Theta_S]``, dimension ``3k + V + 1``."""
    parts = [np.atleast_1d(np.asarray(p, dtype=float)) for p in (Theta, Theta_dot, h, v, Theta_S)]
    return np.concatenate(parts)


def dimension_reduction(k: int, V: int) -> int:
    """Dimensions saved by Eq. (6) over Eq. (7): ``(3k + V + 1) - (k + V + 2) = 2k - 1``."""
    return (3 * k + V + 1) - (k + V + 2)
