"""The operator e-stop behind the viewer's red E-STOP button (issue 7, item 3; Sec. III-D's safe
hold on hardware). No equation of the paper is implemented here.

What the button does depends on what runs the walker:

* **a robot** (``eed learn --robot ... --view``): :class:`SwitchEStop` engages the safety layer's
  latched :class:`hardware.safety.EStopSwitch` -- from then on only zero velocities reach the wire,
  the trial ends with ``"estop"``, and the next trial waits until an operator re-arms (the page's
  Re-arm button, or 'r' on the keyboard). The viewer never blocks the control loop for it.
* **the simulation** (``eed learn --view``, the demos): :class:`SimEStop` is a latched flag the
  producer checks each step; while it is engaged the producer *halts* (the replica is frozen where it
  is, nothing is lost: the samples so far stay in the run directory, Ctrl-C ends the run as usual and
  ``eed learn --resume`` continues it). Re-arm lets it step on.

Both satisfy :class:`EStop`: ``trigger(reason)``, ``rearm()``, ``engaged``, ``reason``, ``count``,
and ``halts_loop`` (True when the producer must hold still itself, i.e. nothing else enforces it).
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class EStop(Protocol):
    """What the viewer's E-STOP and Re-arm buttons call (from viser's thread pool)."""

    halts_loop: bool

    def trigger(self, reason: str = "operator") -> None: ...
    def rearm(self) -> None: ...
    @property
    def engaged(self) -> bool: ...
    @property
    def reason(self) -> str | None: ...


class SwitchEStop:
    """The viewer's view of a hardware e-stop switch (anything with ``trigger(reason)``,
    ``clear()``, ``engaged``, ``reason``, ``count``, e.g. :class:`hardware.safety.EStopSwitch`): the
    safety layer enforces it, so the producer never halts for it here."""

    halts_loop = False

    def __init__(self, switch) -> None:
        for attr in ("trigger", "clear", "engaged"):
            if not hasattr(switch, attr):
                raise TypeError(f"an e-stop switch needs .{attr}; got {type(switch).__name__}")
        self.switch = switch

    def trigger(self, reason: str = "operator") -> None:
        self.switch.trigger(reason)

    def rearm(self) -> None:
        self.switch.clear()

    @property
    def engaged(self) -> bool:
        return bool(self.switch.engaged)

    @property
    def reason(self) -> str | None:
        return getattr(self.switch, "reason", None)

    @property
    def count(self) -> int:
        return int(getattr(self.switch, "count", 0))

    def hold(self, give_up=lambda: False, poll: float = 0.05) -> bool:
        return False


class SimEStop(SwitchEStop):
    """A latched e-stop for a simulated producer -- the safety layer's own
    :class:`hardware.safety.EStopSwitch`, with :meth:`hold`, which blocks the producer's thread while
    it is engaged. Safe to call from any thread."""

    halts_loop = True

    def __init__(self) -> None:
        from hardware.safety import EStopSwitch

        super().__init__(EStopSwitch())
        self.holds = 0
        """How many producer steps were held back by it."""

    def hold(self, give_up=lambda: False, poll: float = 0.02) -> bool:
        """Block while engaged (the caller's thread is the producer), until re-armed or
        ``give_up()`` is true; returns True if it held at all."""
        if not self.engaged:
            return False
        self.holds += 1
        while self.engaged and not give_up():
            time.sleep(poll)
        return True


def estop_for(env) -> SimEStop | SwitchEStop:
    """The e-stop the viewer should offer for ``env``: the safety layer's switch of a robot
    (``env.robot.switch``, see :mod:`hardware.learning`), else a :class:`SimEStop`."""
    switch = getattr(getattr(env, "robot", None), "switch", None)
    return SwitchEStop(switch) if switch is not None else SimEStop()


def estop_markdown(estop: EStop | None) -> str:
    """The state line under the E-STOP button."""
    if estop is None:
        return "e-stop: *not available for this source*"
    if not estop.engaged:
        return "e-stop: armed (running)"
    what = ("robot holds zero velocity until re-armed" if not estop.halts_loop
            else "simulation halted, samples kept; Re-arm continues, Ctrl-C ends the run")
    return f"**E-STOP ENGAGED** ({estop.reason or 'operator'}): {what}"

