"""The safety layer: the one path from any controller to the wire (Sec. IV-A1, III-D).

Implements, for every command a controller sends:

* the velocity clamp |theta_dot^act_i| <= 6 rad/s and "no driving further beyond a joint limit",
  by calling :func:`eed.actuation.clamp_actuator_velocities` (the only clamp in the package);
* the hardware termination of Sec. III-D: a joint outside theta1 in [36.5, 143.5] deg or
  theta2 in [-40.5, 83.5] deg ends the trial, and from then on the layer commands a safe hold
  (zero actuator velocity) until a new trial starts;
* the 40 Hz deadline (defined here, and only here; everything else counts with
  :func:`is_deadline_miss` or reads :attr:`SafeRobot.deadline_misses`):

  - the **control-step latency** of frame k is ``t_send(k) - t_arrival(k)``: from the moment frame
    k reached the controller's host (the kernel's receive stamp when the link gives one,
    :attr:`hardware.udp_robot.UdpRobot.last_arrival`; else when the frame was read) to the moment
    the command answering it was handed to the link. A frame that waited in the socket because the
    controller was still busy with the previous one is timed from its arrival;
  - a **deadline miss** is a frame whose command left later than 1/f = 25 ms after it arrived
    (it is still sent, clamped: the robot's watchdog is the backstop), or a frame that was never
    answered because a newer one had already arrived when the controller read
    (``frames_superseded`` of the link);
  - the robot's own view (the emulator's ``periods_without_answer``: periods it stepped before the
    answering command arrived) is reported beside it, not mixed into it;
* the operator e-stop (keyboard thread and a callable hook for the viser page): latched; after it
  only zero commands leave, until an operator :meth:`SafeRobot.rearm`.

:class:`SafeRobot` wraps any :class:`hardware.interface.Robot` and is itself a Robot, so a
controller cannot tell it is there, and cannot get around it when it is given only the wrapper.
"""

from __future__ import annotations

import atexit
import os
import select
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from eed.actuation import CommandError, clamp_actuator_velocities, within_joint_limits
from eed.params import RobotParams, param
from hardware.interface import HardwareFrame, Robot

ZERO = np.zeros(4)


@dataclass(frozen=True)
class SafetyParams:
    """Limits the safety layer enforces; robot limits come from :class:`eed.params.RobotParams`."""

    deadline: float = param(
        1.0 / RobotParams().f_control, "1/f", "s", "Sec. IV-A1: 40 Hz control, one period per step"
    )
    watchdog_timeout: float = param(
        0.100, "-", "s",
        "issue 7: no valid command for 100 ms -> the robot holds position (chosen there)",
    )


def is_deadline_miss(latency: float, deadline: float = SafetyParams().deadline) -> bool:
    """A control step of ``latency`` s (frame arrival -> command sent) missed its deadline when
    ``latency > deadline`` (1/f = 25 ms): the module docstring defines the terms."""
    return bool(latency > deadline)


class EStopSwitch:
    """A latched emergency-stop flag, safe to trigger from any thread (keyboard, viser, code)."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self._lock = threading.Lock()
        self.reason: str | None = None
        self.count = 0
        self.quit_requested = False

    def trigger(self, reason: str = "operator") -> None:
        """Engage the e-stop (idempotent except for the count). This is the hook viser calls."""
        with self._lock:
            self.count += 1
            if not self._event.is_set():
                self.reason = reason
            self._event.set()

    __call__ = trigger

    def request_quit(self) -> None:
        self.quit_requested = True
        self.trigger("operator quit")

    @property
    def engaged(self) -> bool:
        return self._event.is_set()

    def clear(self) -> None:
        with self._lock:
            self._event.clear()
            self.reason = None


def _stdin_fd() -> int | None:
    try:
        return sys.stdin.fileno()
    except (AttributeError, ValueError, OSError):  # io.UnsupportedOperation is an OSError
        return None


class KeyboardEStop:
    """A small thread reading single keys: 'e' (or space) engages the e-stop, 'q' quits (e-stop and
    stop the run), 'r' re-arms after an e-stop (the operator has made the robot safe).

    Reads ``fd`` (stdin by default) only when it is a tty, in cbreak mode (no Enter needed),
    restoring the terminal on :meth:`stop`. ``require_tty=False`` lets tests feed a pipe.
    """

    def __init__(self, switch: EStopSwitch, fd: int | None = None, require_tty: bool = True) -> None:
        self.switch = switch
        self.fd = _stdin_fd() if fd is None else fd
        self.require_tty = require_tty
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._saved_tty = None
        self.keys_seen = 0

    def start(self) -> bool:
        """Start the thread; False (and no thread) when ``fd`` is not a tty and one is required."""
        if self.fd is None:  # no real stdin (e.g. under pytest or a service manager)
            return False
        is_tty = os.isatty(self.fd)
        if self.require_tty and not is_tty:
            return False
        if is_tty:
            import termios
            import tty

            self._saved_tty = termios.tcgetattr(self.fd)
            tty.setcbreak(self.fd)
            atexit.register(self.stop)  # the terminal is restored even if nobody calls stop()
        self._thread = threading.Thread(target=self._run, name="keyboard-estop", daemon=True)
        self._thread.start()
        return True

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.fd], [], [], 0.05)
            if not ready:
                continue
            data = os.read(self.fd, 64)
            if not data:  # EOF: nothing more will come
                return
            for ch in data.decode("ascii", "ignore").lower():
                self.keys_seen += 1
                if ch in ("e", " "):
                    self.switch.trigger("keyboard")
                elif ch == "q":
                    self.switch.request_quit()
                elif ch == "r" and not self.switch.quit_requested:
                    self.switch.clear()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._saved_tty is not None:
            import termios

            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved_tty)
            self._saved_tty = None


class SafeRobot:
    """A :class:`Robot` that makes every command safe before the wrapped robot sends it.

    ``trial_end`` is None while the trial runs, else why it ended (``"joint_limit"``,
    ``"estop"``); ``deadline_misses`` and ``counts`` are the running tallies reported at the end.
    """

    def __init__(self, robot: Robot, robot_params: RobotParams = RobotParams(),
                 safety: SafetyParams = SafetyParams(), switch: EStopSwitch | None = None,
                 clock=time.monotonic) -> None:
        self.robot = robot
        self.robot_params = robot_params
        self.safety = safety
        self.switch = switch if switch is not None else EStopSwitch()
        self.clock = clock
        self.last_frame: HardwareFrame | None = None
        self._t_read: float | None = None
        """Arrival time of the frame the next command answers (None: already answered)."""
        self.last_latency: float | None = None
        """Control-step latency of the last answered frame, s (module docstring)."""
        self.frames_skipped = 0
        """Frames never answered: superseded in the link by a newer one (each is a deadline miss)."""
        self._estop_sent = False
        self.trial_end: str | None = None
        self.deadline_misses = 0
        self._superseded_seen = int(getattr(robot, "frames_superseded", 0))
        self.counts: Counter[str] = Counter()
        self.last_sent: np.ndarray = ZERO.copy()

    # --- Robot protocol -----------------------------------------------------------------------
    def connect(self) -> None:
        self.robot.connect()

    def close(self) -> None:
        try:
            self.robot.send(ZERO.copy())
        finally:
            self.robot.close()

    def start_trial(self, seed: int | None = None, terrain: str = "flat",
                    initial_speed: float = 0.0) -> HardwareFrame:
        """Start a trial; refused while the e-stop is latched (the operator must :meth:`rearm`)."""
        if self.switch.engaged:
            raise RuntimeError("e-stop is engaged: call rearm() (an operator action) before a new trial")
        self.trial_end = None
        self._estop_sent = False
        frame = self.robot.start_trial(seed=seed, terrain=terrain, initial_speed=initial_speed)
        self._observe(frame)
        return frame

    def read(self) -> HardwareFrame:
        frame = self.robot.read()
        self._observe(frame)
        return frame

    def send(self, theta_act_dot_cmd) -> np.ndarray:
        """Make the command safe and send it; returns what went to the wire.

        Order: e-stop or ended trial -> zeros; no frame read yet -> zeros; otherwise
        ``clamp_actuator_velocities(u, theta)`` with theta = theta^act + theta^spr of the last
        frame (Eq. 38). A non-finite or misshapen command sends zeros, then raises CommandError.
        """
        if self._t_read is not None:
            self.last_latency = self.clock() - self._t_read
            self.deadline_misses += is_deadline_miss(self.last_latency, self.safety.deadline)
        self._t_read = None  # one command per frame counts against its deadline
        if self.switch.engaged:
            self._engage_estop()
            return self._emit(ZERO.copy(), "zero_estop")
        if self.trial_end is not None:
            return self._emit(ZERO.copy(), "zero_trial_ended")
        if self.last_frame is None:
            return self._emit(ZERO.copy(), "zero_no_frame")
        try:
            u = clamp_actuator_velocities(theta_act_dot_cmd, self.last_frame.sensor.theta,
                                          self.robot_params)
        except CommandError:
            self._emit(ZERO.copy(), "zero_bad_command")
            raise
        raw = np.asarray(theta_act_dot_cmd, dtype=float)
        return self._emit(u, "clamped" if not np.array_equal(u, raw) else "passed")

    def estop(self) -> None:
        self.switch.trigger("controller")
        self._engage_estop()

    # --- operator -----------------------------------------------------------------------------
    def rearm(self) -> None:
        """Operator action: clear the latched e-stop so that a new trial may start."""
        self.switch.clear()
        self._estop_sent = False
        self.counts["rearm"] += 1

    def report(self) -> dict:
        return {"deadline_misses": self.deadline_misses, "frames_skipped": self.frames_skipped,
                "trial_end": self.trial_end,
                "estop": self.switch.engaged, "estop_reason": self.switch.reason,
                **{f"commands_{k}": v for k, v in sorted(self.counts.items())}}

    @property
    def link_start_times(self) -> dict:
        """The link's account of its last trial start (:attr:`UdpRobot.trial_start_times`), or {}
        for a link that keeps none."""
        times = getattr(self.robot, "trial_start_times", None)
        return times if isinstance(times, dict) else {}

    @property
    def frame_arrival(self) -> float | None:
        """Arrival time (this layer's clock) of the last frame read, from which its command's
        latency counts; None before the first frame."""
        return self._t_read

    # --- internals ----------------------------------------------------------------------------
    def _arrival(self) -> float:
        """Arrival time of the frame just read: the link's own stamp when it keeps one on this
        layer's clock (:attr:`UdpRobot.last_arrival`), else now."""
        arrival = getattr(self.robot, "last_arrival", None)
        if arrival is not None and getattr(self.robot, "clock", None) is self.clock:
            return min(float(arrival), self.clock())
        return self.clock()

    def _observe(self, frame: HardwareFrame) -> None:
        # Interpretation (deviations.md H4): limits on theta = theta_act + theta_spr (Eq. 38).
        self.last_frame = frame
        self._t_read = self._arrival()
        skipped = int(getattr(self.robot, "frames_superseded", 0)) - self._superseded_seen
        if skipped > 0:
            self._superseded_seen += skipped
            self.frames_skipped += skipped
            self.deadline_misses += skipped
        if self.trial_end is None and not within_joint_limits(frame.sensor.theta, self.robot_params):
            self.trial_end = "joint_limit"
            self.counts["joint_limit"] += 1
        if self.switch.engaged and self.trial_end is None:
            self.trial_end = "estop"

    def _engage_estop(self) -> None:
        if self.trial_end is None:
            self.trial_end = "estop"
        if not self._estop_sent:
            self._estop_sent = True
            self.robot.estop()

    def _emit(self, u: np.ndarray, kind: str) -> np.ndarray:
        self.counts[kind] += 1
        self.robot.send(u)
        self.last_sent = u
        return u
