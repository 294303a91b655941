"""The robot interface: what any controller may ask of a robot (Sec. IV-A1, III-D, V-B).

Implements the hardware side of Sec. IV-A1 and V-B of Kuo, Shin, Matsubara (RA-L 2023):

* a robot is read and commanded at f = 40 Hz; a reading is a timestamped :class:`SensorFrame`
  (actuator and spring encoders, IMU torso pitch, foot forces; Table I) plus the IMU z-rotation
  and the boom angle of the boom the robot walks around;
* the only command is four actuator velocities theta_dot^act (rad/s), limited to +-6 rad/s by
  :func:`eed.actuation.clamp_actuator_velocities` inside :mod:`hardware.safety`;
* distance walked, as the paper measures it on the boom (Sec. V-B)::

      d = r_boom * (psi_z - psi_z0)        (psi_z the accumulated, unwrapped IMU z-rotation)

  with ``r_boom = 8.23 m / (270 deg)``, since the paper equates the boom reaching 270 deg with
  ~8.23 m walked (Sec. III-D, V-B).

A robot vendor's driver, the UDP client of the emulator (:mod:`hardware.udp_robot`) and any
in-process replica all implement :class:`Robot`; the control loop above it does not change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from eed.observation import SensorFrame
from eed.params import DEG, TerminationParams, param


@dataclass(frozen=True)
class BoomParams:
    """The rotational boom the hardware robot is attached to (Sec. IV-A1, V-B)."""

    target_angle: float = param(
        270.0 * DEG, "-", "rad", "Sec. V-B: success = the boom reaching 270 deg rotation"
    )
    target_distance: float = param(
        TerminationParams().boom_length_distance, "-", "m",
        "Sec. III-D, V-B: 270 deg of boom rotation is ~8.23 m walked",
    )

    @property
    def radius(self) -> float:
        """Boom radius r_boom = 8.23 m / (1.5 pi rad) ~ 1.746 m, in metres (derived, Sec. V-B)."""
        return self.target_distance / self.target_angle


def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi], as an IMU reports its z-rotation (heading)."""
    w = math.remainder(float(a), 2.0 * math.pi)
    return math.pi if w == -math.pi else w


class YawAccumulator:
    """Unwraps a stream of IMU z-rotations psi_z in (-pi, pi] into an accumulated rotation.

    Correct as long as consecutive readings differ by less than pi: at 40 Hz that allows a
    boom rate of 20 pi rad/s, far beyond the robot (0.4 m/s / 1.746 m ~ 0.23 rad/s).
    """

    def __init__(self) -> None:
        self._last: float | None = None
        self.total: float = 0.0
        """Accumulated z-rotation since the first reading (or the last :meth:`reset`), rad."""

    def reset(self) -> None:
        self._last = None
        self.total = 0.0

    def update(self, psi_z: float) -> float:
        """Feed one reading (rad, any wrap); returns the accumulated rotation (rad)."""
        psi_z = float(psi_z)
        if not math.isfinite(psi_z):
            raise ValueError(f"IMU z-rotation is not finite: {psi_z!r}")
        if self._last is not None:
            self.total += wrap_angle(psi_z - self._last)
        self._last = psi_z
        return self.total


def distance_walked(accumulated_yaw: float, boom: BoomParams = BoomParams()) -> float:
    """Distance along the boom's circle, d = r_boom * accumulated z-rotation (m), Sec. V-B."""
    # Interpretation (deviations.md H1): r_boom from the paper's 270 deg ~ 8.23 m equivalence.
    return boom.radius * float(accumulated_yaw)


# Status bits a robot reports with every frame (the emulator sets them; a real driver should too).
STATUS_WATCHDOG_HOLD = 1 << 0
"""No valid command for the watchdog timeout: the robot holds position (zero velocity)."""
STATUS_ESTOP = 1 << 1
"""The e-stop is latched: the robot applies only zero velocity."""
STATUS_JOINT_LIMIT = 1 << 2
"""A joint is outside its hardware range (Sec. III-D)."""
STATUS_STAND_IN = 1 << 3
"""The frame comes from the stand-in dynamics of the emulator, not from a robot model."""
STATUS_FAULT = 1 << 4
"""The robot (or the emulator's replica) reports a fault and holds until a new trial."""
STATUS_NAMES = {
    STATUS_WATCHDOG_HOLD: "watchdog_hold",
    STATUS_ESTOP: "estop",
    STATUS_JOINT_LIMIT: "joint_limit",
    STATUS_STAND_IN: "stand_in",
    STATUS_FAULT: "fault",
}


@dataclass(frozen=True)
class HardwareFrame:
    """One reading of the robot: the sensor frame plus what only the hardware has."""

    seq: int
    """Sequence number of the reading on the wire (robot -> controller)."""
    stamp: float
    """Robot clock when the sensors were sampled, s (the robot's own monotonic clock)."""
    sensor: SensorFrame
    """Encoders, IMU pitch, foot forces (Table I)."""
    imu_yaw: float
    """IMU z-rotation psi_z, rad, as the IMU reports it (wrapped to (-pi, pi])."""
    boom_angle: float
    """Boom encoder angle since the trial started, rad (unwrapped)."""
    u_applied: np.ndarray = field(default_factory=lambda: np.zeros(4))
    """Actuator velocity command the robot applied at this step (after its own clamp/hold), rad/s."""
    status: int = 0
    """OR of the ``STATUS_*`` bits."""
    trial: int = 0
    """Trial counter of the robot (incremented by every accepted reset)."""
    cmd_seq: int = 0
    """Sequence number of the last valid command the robot received (0: none yet)."""
    cmd_age: float = math.inf
    """Robot-clock age of that command when this frame was sampled, s (inf: none yet)."""

    def __post_init__(self) -> None:
        u = np.asarray(self.u_applied, dtype=float)
        if u.shape != (4,):
            raise ValueError(f"HardwareFrame.u_applied must have shape (4,), got {u.shape}")
        object.__setattr__(self, "u_applied", u)
        for name in ("stamp", "imu_yaw", "boom_angle"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"HardwareFrame.{name} is not finite")

    def has(self, bit: int) -> bool:
        return bool(self.status & bit)

    def status_names(self) -> list[str]:
        return [name for bit, name in STATUS_NAMES.items() if self.status & bit]


@runtime_checkable
class Robot(Protocol):
    """What a controller may do with a robot. Implemented by :class:`hardware.udp_robot.UdpRobot`
    (the emulator or any driver speaking :mod:`hardware.protocol`) and by
    :class:`hardware.safety.SafeRobot` (which wraps any other Robot)."""

    def connect(self) -> None:
        """Open the link; afterwards :meth:`read` returns frames."""

    def close(self) -> None:
        """Close the link (the robot's watchdog then holds position)."""

    def start_trial(self, seed: int | None = None, terrain: str = "flat",
                    initial_speed: float = 0.0) -> HardwareFrame:
        """Begin a new trial (on the emulator: reset the replica, moving forward at
        ``initial_speed`` m/s; on hardware: the operator has placed, and if asked launched, the
        robot) and return its first frame."""

    def read(self) -> HardwareFrame:
        """Block until the next 40 Hz reading and return it (the robot is the clock)."""

    def send(self, theta_act_dot_cmd: np.ndarray) -> None:
        """Command four actuator velocities (rad/s), order (theta1 L, theta2 L, theta1 R, theta2 R)."""

    def estop(self) -> None:
        """Emergency stop: the robot latches zero velocity until a new trial is started."""
