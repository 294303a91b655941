"""The sensor frame: what the robot measures at one 40 Hz control step (Table I, Sec. IV-A).

This is the boundary between a robot (the MuJoCo replica in ``eed.sim`` or real hardware behind
``hardware``) and everything downstream (energy state, model, planner). Nothing downstream reads
simulator internals: it reads a :class:`SensorFrame`.

Joint 4-vectors are ordered ``(theta1 left, theta2 left, theta1 right, theta2 right)``; the legs are
indexed ``LEFT = 0`` and ``RIGHT = 1``. Angles follow the conventions of :mod:`eed.params`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

LEFT, RIGHT = 0, 1
LEG_NAMES = ("left", "right")


def leg_slice(leg: int) -> slice:
    """Indices of (theta1, theta2) of ``leg`` inside a joint 4-vector."""
    if leg not in (LEFT, RIGHT):
        raise ValueError(f"leg must be 0 (left) or 1 (right), got {leg!r}")
    return slice(2 * leg, 2 * leg + 2)


@dataclass(frozen=True)
class SensorFrame:
    """One timestamped reading of the robot's sensors (Table I).

    Velocities are those the robot can measure or differentiate: on the replica they are exact,
    on hardware the driver differentiates encoders.
    """

    t: float
    """Time since the trial started, s."""
    theta_act: np.ndarray
    """Actuator encoder angles theta^act (4,), rad (Eq. 38)."""
    theta_spr: np.ndarray
    """Spring encoder deflections theta^spr (4,), rad (Eq. 38)."""
    theta_act_dot: np.ndarray
    """Actuator velocities (4,), rad/s."""
    theta_spr_dot: np.ndarray
    """Spring deflection rates (4,), rad/s."""
    theta_T: float
    """Torso pitch from the IMU, rad (sense of Eq. 33)."""
    theta_T_dot: float
    """Torso pitch rate from the IMU, rad/s."""
    F_foot: np.ndarray
    """Ground reaction force magnitude per foot (left, right), N."""
    extras: dict = field(default_factory=dict)
    """Source-specific ground truth for cross-checks only (e.g. MuJoCo energies, true hip position);
    never read by the learning loop."""

    def __post_init__(self) -> None:
        arrays = []
        for name, n in (("theta_act", 4), ("theta_spr", 4), ("theta_act_dot", 4),
                        ("theta_spr_dot", 4), ("F_foot", 2)):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (n,):
                raise ValueError(f"SensorFrame.{name} must have shape ({n},), got {arr.shape}")
            object.__setattr__(self, name, arr)
            arrays.append(arr)
        arrays.append(np.array([self.t, self.theta_T, self.theta_T_dot], dtype=float))
        if not np.isfinite(np.concatenate(arrays)).all():
            raise ValueError("SensorFrame holds a NaN or infinite reading")

    @property
    def theta(self) -> np.ndarray:
        """Joint angles theta = theta^act + theta^spr (Eq. 38), (4,)."""
        return self.theta_act + self.theta_spr

    @property
    def theta_dot(self) -> np.ndarray:
        """Joint rates, (4,)."""
        return self.theta_act_dot + self.theta_spr_dot


FRAME_FIELDS = ("theta_act (4)", "theta_spr (4)", "theta_act_dot (4)", "theta_spr_dot (4)",
                "theta_T", "theta_T_dot", "F_foot (2)")
"""Layout of a frame as one vector (20 values): the trial logs' ``frame``, for offline re-analysis of
a run in any state formulation."""


def frame_vector(frame: SensorFrame) -> np.ndarray:
    """The readings of a sensor frame as one vector (``FRAME_FIELDS``)."""
    return np.concatenate([frame.theta_act, frame.theta_spr, frame.theta_act_dot, frame.theta_spr_dot,
                           [frame.theta_T, frame.theta_T_dot], frame.F_foot])


def frame_from_vector(v, t: float = 0.0) -> SensorFrame:
    """The inverse of :func:`frame_vector` (the time is not in the vector: ``t``)."""
    v = np.asarray(v, dtype=float)
    if v.shape != (20,):
        raise ValueError(f"a frame vector has 20 values ({', '.join(FRAME_FIELDS)}), got shape {v.shape}")
    return SensorFrame(t=float(t), theta_act=v[0:4].copy(), theta_spr=v[4:8].copy(), theta_act_dot=v[8:12].copy(),
                       theta_spr_dot=v[12:16].copy(), theta_T=float(v[16]), theta_T_dot=float(v[17]),
                       F_foot=v[18:20].copy())
