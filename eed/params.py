"""Parameters of the robot, the gait and the planner, one frozen dataclass per group.

Every field is declared with :func:`param`, which records its paper symbol, its unit and its source
(a figure, table or section of Kuo, Shin, Matsubara, RA-L 2023, or "chosen here because ...").
``tests/test_params.py`` checks that no field lacks them. Angles are stored in radians; the degree
values of the paper are written next to them.

Sign conventions (see also ``papers/kuo2023_eed/deviations.md``, row C1):

* World frame: x forward (the walking direction), z up, y to the robot's left.
* Joint angles theta1 (thigh) and theta2 (lever) are measured in the torso frame from the torso's
  *backward* axis, increasing back -> down -> forward, so a link at angle t points along
  ``u(t) = (-cos t, -sin t)``. With Eq. (34)-(35) this makes psi > 0 put the foot *behind* the hip,
  as the paper's rear (support) leg at ``psi^w = +0.5 theta_stride`` requires for walking toward +x.
* Torso pitch theta_T has the sense of psi (Eq. 33: ``psi^w = psi + theta_T``): positive pitches the
  front of the torso down.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

DEG = math.pi / 180.0
"""One degree in radians."""


def param(default: Any, symbol: str, unit: str, source: str) -> Any:
    """A dataclass field that carries its paper symbol, unit and source as metadata."""
    return field(default=default, metadata={"symbol": symbol, "unit": unit, "source": source})


def describe(params: Any) -> list[dict[str, Any]]:
    """Rows ``{name, value, symbol, unit, source}`` for every field of a parameter dataclass."""
    return [
        {"name": f.name, "value": getattr(params, f.name), **f.metadata}
        for f in dataclasses.fields(params)
    ]


@dataclass(frozen=True)
class RobotParams:
    """The spring-loaded biped of Fig. 3 and Sec. IV-A1."""

    m: float = param(11.25, "m", "kg", "Fig. 3 caption: total mass")
    g: float = param(
        9.81, "|g|", "m/s^2",
        "chosen here: MuJoCo's default gravity, used everywhere (deviation D2: the paper's "
        "54.426 J of Eq. 19 needs g between 9.806 and 9.81)",
    )
    l_thigh: float = param(0.25, "l_thigh", "m", "Fig. 3 caption")
    l_shin: float = param(0.25, "l_shin", "m", "Fig. 3 caption")
    l_rod: float = param(0.25, "l_rod", "m", "Fig. 3 caption (equals l_thigh: parallelogram)")
    l_lever: float = param(0.0705, "l_lever", "m", "Fig. 3 caption")
    l_knee: float = param(0.0705, "l_knee", "m", "Fig. 3 caption (equals l_lever: parallelogram)")
    theta_knee: float = param(110.0 * DEG, "theta_knee", "rad", "Fig. 3 caption: 110 deg")
    k_thigh: float = param(150.0, "k_thigh", "N m/rad", "Fig. 3 caption: spring on theta1")
    k_lever: float = param(150.0, "k_lever", "N m/rad", "Fig. 3 caption: spring on theta2")
    u_max: float = param(6.0, "|theta_dot_act|max", "rad/s", "Sec. IV-A1: actuator velocity limit")
    f_control: float = param(40.0, "f", "Hz", "Sec. IV-A1: actuators velocity-controlled at 40 Hz")
    theta1_min: float = param(36.5 * DEG, "theta1_min", "rad", "Sec. III-D: hardware limit 36.5 deg")
    theta1_max: float = param(143.5 * DEG, "theta1_max", "rad", "Sec. III-D: hardware limit 143.5 deg")
    theta2_min: float = param(-40.5 * DEG, "theta2_min", "rad", "Sec. III-D: hardware limit -40.5 deg")
    theta2_max: float = param(83.5 * DEG, "theta2_max", "rad", "Sec. III-D: hardware limit 83.5 deg")
    phi_stop: float = param(
        3.0 * DEG, "phi_stop", "rad",
        "chosen here: knee stop against hyperextension (walking-notes: the first kick drives phi "
        "below 0 without one); 3 deg keeps Eq. (37)'s sin(phi) away from 0",
    )

    @property
    def dt(self) -> float:
        """Control period 1/f in seconds (25 ms)."""
        return 1.0 / self.f_control

    @property
    def l_leg(self) -> float:
        """l_thigh + l_shin, the factor of Eq. (36)-(37), in metres."""
        return self.l_thigh + self.l_shin

    @property
    def spring_constants(self) -> tuple[float, float, float, float]:
        """Diagonal of K for the four springs, ordered like every 4-vector of joints here:
        (theta1 left, theta2 left, theta1 right, theta2 right)."""
        return (self.k_thigh, self.k_lever, self.k_thigh, self.k_lever)


@dataclass(frozen=True)
class GaitParams:
    """Walking gait parameters of Sec. III-A2 and IV-C1."""

    phi_min: float = param(14.0 * DEG, "phi_min", "rad", "Sec. IV-C1: 14 deg, defines L_stan")
    phi_max: float = param(37.0 * DEG, "phi_max", "rad", "Sec. IV-C1: 37 deg, defines L_lift")
    theta_stride: float = param(28.0 * DEG, "theta_stride", "rad", "Sec. IV-C1: 28 deg")
    v_p: float = param(0.4, "v_p", "m/s", "Sec. IV-C1: target CoM velocity at the peak, x only")
    F_liftoff: float = param(5.0, "|F_sup|", "N", "Sec. IV-C1: DS -> SS when |F_sup| <= 5 N")
    F_touchdown: float = param(20.0, "|F_swg|", "N", "Sec. IV-C1: SS -> DS when |F_swg| >= 20 N")
    theta_T_ss: float = param(
        -5.0 * DEG, "theta_T (SS)", "rad", "Sec. IV-C3: torso kept at -5 deg during SS"
    )

    def with_speed(self, v_p: float) -> "GaitParams":
        """The same gait at another peak speed (Sec. V-A3, Fig. 10)."""
        if not math.isfinite(v_p) or v_p < 0:
            raise ValueError(f"v_p must be a finite non-negative speed in m/s, got {v_p!r}")
        return dataclasses.replace(self, v_p=v_p)


@dataclass(frozen=True)
class PlannerParams:
    """pMPC and state-aware control space (Sec. II-B, III-D, IV-C4)."""

    H: int = param(3, "H", "steps", "Sec. III-D: horizon H = 3")
    delta_sim: float = param(1.2, "delta", "rad/s", "Sec. IV-C4: 1.2 rad/s in simulation")
    delta_hw: float = param(0.6, "delta", "rad/s", "Sec. IV-C4: 0.6 rad/s on hardware")
    alpha: float = param(40.0, "alpha", "1/s", "Sec. IV-C4, Eq. (27)-(28): alpha = control frequency")


@dataclass(frozen=True)
class TerminationParams:
    """Trial termination conditions of Sec. III-D."""

    target_distance: float = param(20.0, "-", "m", "Sec. III-D: 20 m target distance (simulation)")
    P_z_fall: float = param(0.35, "P_z", "m", "Sec. III-D: fall over when P_z <= 0.35 m")
    P_x_dot_back: float = param(-0.75, "P_x_dot", "m/s", "Sec. III-D: falling back when <= -0.75")
    boom_length_distance: float = param(
        8.23, "-", "m", "Sec. III-D, V-B: hardware target, boom at 270 deg (~8.23 m)"
    )
