"""One control step's view of the robot, measured once (Sec. III-D, IV-C; the "state" box of Fig. 4).

At step t the agent turns the sensor frame into

* the gait phase and support leg (Sec. IV-C1, :class:`eed.gait.phases.PhaseTracker`);
* the measurements with that support leg (Table I; :func:`eed.states.measure`: kinematics of
  Appendix A, energies of Eq. 3-10 and 18) and the state x_t of the run's formulation (Eq. 16, 31
  or 32);
* this step's control space (Eq. 24-30, H = 1): the box [lo, hi] and the theoretical control u*
  (Eq. 26 in DS, Eq. 27-28 in SS).

:class:`ControlStep` holds them; it flows, unchanged, to the control source, the controller, the
ahead plan and the transition record, so nothing downstream measures the frame again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eed import kinematics
from eed.gait.control_space import Mode
from eed.gait.phases import GaitPhase
from eed.gait.problem import StepProblem, step_problem
from eed.observation import SensorFrame, leg_slice
from eed.params import GaitParams, PlannerParams, RobotParams
from eed.states import Measurements


@dataclass(frozen=True)
class ControlStep:
    """Step t, measured: phase and support leg, measurements, state and control space."""

    frame: SensorFrame
    gait_phase: GaitPhase
    gait: GaitParams
    """The gait at this step's speed (v_p may change with the distance walked, Fig. 10)."""
    m: Measurements
    """The frame measured with this phase's support leg (Table I)."""
    x: np.ndarray
    """The state x_t of the run's formulation (Eq. 16, 31 or 32)."""
    rate: float
    """``psi^w_sup_dot = psi_sup_dot + theta_T_dot``: forecasts the SS references (deviation G5)."""
    phi_sup_act: float
    """The support leg's actuator-side inner angle (Eq. 34 of ``theta_act``): the DS knee guard (G9)."""
    problem: StepProblem
    """This step's control space (Eq. 24-30, H = 1) and, in SS, its swing references (Eq. 12-13)."""

    @property
    def phase(self) -> str:
        return self.gait_phase.phase

    @property
    def support(self) -> int:
        return self.gait_phase.support

    @property
    def lo(self) -> np.ndarray:
        """Lower bounds of this step's control (U,)."""
        return self.problem.box.lo[0]

    @property
    def hi(self) -> np.ndarray:
        """Upper bounds of this step's control (U,)."""
        return self.problem.box.hi[0]

    @property
    def u_star(self) -> np.ndarray:
        """The theoretical control u* of this step (Eq. 26 / 27-28), inside the box."""
        return np.clip(self.problem.box.u_star[0], self.lo, self.hi)


def support_rate(frame: SensorFrame, m: Measurements) -> float:
    """``psi^w_sup_dot``, the support leg's world rotation rate (Eq. 33 differentiated)."""
    return m.sup.psi_dot + frame.theta_T_dot


def actuator_phi(frame: SensorFrame, leg: int, robot: RobotParams) -> float:
    """The actuator-side inner angle of ``leg`` (Eq. 34 on ``theta_act``)."""
    return float(kinematics.task_from_local(*frame.theta_act[leg_slice(leg)], robot.theta_knee)[0])


def control_step(frame: SensorFrame, gait_phase: GaitPhase, m: Measurements, x: np.ndarray, *,
                 layout, mode: Mode, delta: float, robot: RobotParams, gait: GaitParams,
                 planner: PlannerParams) -> ControlStep:
    """Assemble step t from its frame, phase and measurements (``m`` with this phase's support leg,
    ``x`` its state vector): the control space of ``mode`` with half-width ``delta``."""
    rate = support_rate(frame, m)
    phi_act = actuator_phi(frame, gait_phase.support, robot)
    problem = step_problem(gait_phase.phase, x, layout, rate, H=1, mode=mode, delta=delta, robot=robot,
                           gait=gait, planner=planner, phi_sup_act=phi_act, with_loss=False)
    return ControlStep(frame, gait_phase, gait, m, x, rate, phi_act, problem)
