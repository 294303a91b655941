"""The MuJoCo replica (:mod:`eed.sim`) as a viewer producer, for ``eed view --demo --walker replica``.

Each 40 Hz step (Sec. IV-A1) advances :class:`eed.sim.WalkerEnv` and reports the energy-state of
Eq. (16)-(18) from :func:`eed.states.measure` (support leg from the gait's phase tracker, Sec. IV-C1:
DS -> SS at ``|F_sup| <= 5 N``, SS -> DS at ``|F_swg| >= 20 N``) against E* of Eq. (19).

Modes (no learning here; the pMPC's predictions come with the learning loop):

* ``stand`` -- zero actuator commands: the replica stands in double support (passive demo);
* ``scripted`` -- the "No pMPC" theoretical controls of Sec. V-A2 (Eq. 25-28 via
  :func:`eed.gait.problem.theoretical_control`) with the PD holds of Sec. IV-C3
  (:func:`eed.gait.controller.control`): it tries to walk and falls, trial after trial.

A trial ends on the termination conditions of Sec. III-D (or after ``max_trial_s``) and the next
one starts from a reset.
"""

from __future__ import annotations

import numpy as np

from eed.energy import target_energy
from eed.params import GaitParams, RobotParams
from viz.sources import ViewFrame, energies_dict


class ReplicaWalker:
    """``step()`` / ``frame()`` / ``dt`` / ``model`` like :class:`viz.toy.ToyWalker`."""

    def __init__(self, mode: str = "stand", *, initial_speed: float = 0.3, max_trial_s: float = 10.0,
                 robot: RobotParams = RobotParams(), gait: GaitParams = GaitParams(),
                 command_latency: float = 0.0) -> None:
        from eed.sim import WalkerEnv
        from eed.sim.robot import ReplicaParams

        if mode not in ("stand", "scripted"):
            raise ValueError(f"mode must be 'stand' or 'scripted', got {mode!r}")
        self.mode = mode
        self.env = WalkerEnv(robot, replica=ReplicaParams(command_latency=command_latency))
        self.model = self.env.model
        self.robot, self.gait = robot, gait
        self.dt = robot.dt
        self.initial_speed = 0.0 if mode == "stand" else initial_speed
        self.max_trial_s = max_trial_s
        self.trial = -1
        self.samples_s = 0.0
        self.last_termination: str | None = None
        self.reset()

    def reset(self) -> None:
        from eed.gait.phases import PhaseTracker
        from eed.states import measure

        self.trial += 1
        self.sensor = self.env.reset(seed=self.trial, initial_speed=self.initial_speed)
        left, right = measure(self.sensor, 0, self.robot), measure(self.sensor, 1, self.robot)
        self.tracker = PhaseTracker.start(left.sup.psi_w, right.sup.psi_w, self.sensor.F_foot)

    def set_speed(self, v_p: float) -> None:
        """A new gait speed v_p sets E* (Eq. 19) for the next steps."""
        self.gait = self.gait.with_speed(v_p)

    def _command(self) -> np.ndarray:
        if self.mode == "stand":
            return np.zeros(4)
        from eed import kinematics
        from eed.gait.controller import control
        from eed.gait.problem import theoretical_control
        from eed.observation import leg_slice
        from eed.states import EnergyState, measure

        m = measure(self.sensor, self.tracker.support, self.robot)
        x = EnergyState.from_measurements(m).to_vector()
        phi_act = float(kinematics.task_from_local(
            *self.sensor.theta_act[leg_slice(self.tracker.support)], self.robot.theta_knee)[0])
        u = theoretical_control(self.tracker.phase, x, EnergyState,
                                m.sup.psi_dot + self.sensor.theta_T_dot, robot=self.robot,
                                phi_sup_act=phi_act)
        return control(self.sensor, self.tracker.state, u, robot=self.robot, gait=self.gait)

    def step(self) -> None:
        self.sensor = self.env.step(self._command())
        self.tracker.update(self.sensor.F_foot)
        self.samples_s += self.dt
        reason = self.env.termination()
        if reason is None and self.sensor.t >= self.max_trial_s:
            reason = "time"
        if reason is not None:
            self.last_termination = reason
            self.reset()

    def frame(self) -> ViewFrame:
        from eed.states import measure

        m = measure(self.sensor, self.tracker.support, self.robot)
        return ViewFrame(
            t=self.sensor.t, energies=energies_dict(m.E, target_energy(self.robot, self.gait)),
            phase=self.tracker.phase, trial=self.trial,
            distance=float(self.sensor.extras["distance"]), samples_s=self.samples_s,
            qpos=self.sensor.extras["qpos"], F_foot=self.sensor.F_foot,
            mocap_pos=self.env.data.mocap_pos if self.model.nmocap else None,
            extras={"termination": self.last_termination})
