"""The walking agent: one 40 Hz step of the MBRL process of Fig. 4 (Sec. III-D, IV-C).

Per step t, :meth:`WalkingAgent.act`

1. updates the gait phase from the foot forces (Sec. IV-C1) and measures the frame with the current
   support leg into a :class:`eed.learning.step.ControlStep`: the state x_t and this step's control
   space (Eq. 24-30);
2. takes the control u_t from the run's control source (:mod:`eed.learning.controls`): the ahead
   plan made at t-1 for this step, u*, or a first-trial draw from the box;
3. maps u_t and the PD holds to four actuator commands through the controller and THE clamp
   (:func:`eed.gait.controller.command`), which also returns the task-space control they amount to;
4. plans ahead (Sec. III-D, :mod:`eed.learning.ahead`) from ``p(x_{t+1}) = f_M(x_t, u_t)``, inline
   or on a helper thread; the first planned control is kept for step t+1.

After the robot has moved, :meth:`observe` stores the transition ``(x_t, u_t, x_{t+1})``, x_{t+1}
measured with the *same* support leg as x_t (interpretation L5), and returns the step's record.

With a command latency d (``LearnConfig.command_latency``) the samples follow ``config.transitions``:
``at-action`` pairs the states when a command starts and stops acting, interpolated between frames,
and plans once frame t+1 is in (:meth:`_observe_late`, deviation L18); ``in-flight`` pairs the frames
with the command in flight as a model input, ``(x_t, [u_{t-1}, u_t], x_{t+1})``, and plans in step 4
from ``p(f(x_t, [u_{t-1}, u_t]))`` (:meth:`_in_flight`, deviation L21).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from eed import energy
from eed.gait import controller
from eed.gait.phases import DS, SS, GaitPhase, PhaseTracker, transition
from eed.gait.problem import step_problem
from eed.learning.ahead import InlineAhead, Plan, ThreadedAhead, plan_ahead
from eed.learning.config import LearnConfig
from eed.learning.controls import SOURCES, Choice, Context, ControlSource, paper_controls
from eed.learning.dataset import Dataset
from eed.learning.step import ControlStep, control_step
from eed.learning.timing import extrapolate, extrapolate_accelerating, interpolate, predicted_phase
from eed.observation import SensorFrame, frame_vector
from eed.params import GaitParams, PlannerParams, RobotParams
from eed.planner.pmpc import PMPC, PMPCOptions
from eed.states import STATE_FORMULATIONS, Measurements, measure


@dataclass
class Acted:
    """Step t as it went out: what :meth:`WalkingAgent.observe` records once the robot has moved."""

    step: ControlStep
    choice: Choice
    command: controller.Command
    plan: Plan | None
    """The ahead plan offered to this step (made at t-1), if any."""
    late: object | None
    measured: SensorFrame
    """The frame of step t as read (the step's own frame may be extrapolated to when it acts)."""
    sample_start: tuple[np.ndarray, np.ndarray] | None = None
    """Deviation L21: the sample's input, x_t of the frame as read and ``[u_{t-1}, u_t]``."""


def _padded(v, n: int = 2) -> np.ndarray:
    """``v`` (k <= n,) padded with NaN to (n,) for the step record."""
    out = np.full(n, np.nan)
    v = np.ravel(v)
    out[:v.size] = v
    return out


class WalkingAgent:
    """Phase tracking, state, control source, controller and ahead pMPC for one robot."""

    def __init__(self, config: LearnConfig, models: dict | None = None, *,
                 robot: RobotParams = RobotParams(), gait: GaitParams = GaitParams(),
                 planner: PlannerParams = PlannerParams(), pmpc_options: PMPCOptions | None = None,
                 delta: float | None = None, explore: bool = True, controls: ControlSource | None = None):
        self.config, self.robot, self.planner_params = config, robot, planner
        self.gait_base = gait
        self._gait: tuple | None = None
        self.layout = STATE_FORMULATIONS[config.state]
        self.delta = planner.delta_sim if delta is None else delta
        """The box half-width delta (Sec. IV-C4: 1.2 rad/s in simulation, 0.6 rad/s on hardware)."""
        self.explore = explore
        """A learning trial (exploration allowed); False in evaluation trials."""
        if controls is None:
            beyond = config.options_in_use()
            if beyond:
                raise ValueError(f"the config uses options beyond the paper ({', '.join(beyond)}): "
                                 "pass controls=eed.options.controls(config)")
            controls = paper_controls(config.control_space)
        self.controls = controls
        # Deviation: L32 (option) -- the horizon (config.horizon; the paper's H = 3 by default)
        self.options = dataclasses.replace(pmpc_options or PMPCOptions(), H=config.horizon)
        self.ahead: InlineAhead | ThreadedAhead = InlineAhead()
        self.models: dict = {}
        self.set_models(models or {})
        self.on_command = None
        """Called with this step's command as soon as it is known, before the ahead plan: a robot
        sends it then (``HardwareEnv.send_now``), so the plan's time is not in the command's latency."""
        self.plan_until = None
        """Returns the ``time.monotonic()`` by which the ahead plan must end, or None: a robot's
        (``HardwareEnv.plan_until``: before its next frame is due)."""
        self.lead = config.command_latency * 1e-3
        """s from a frame to the moment the command computed from it starts acting (the latency d)."""
        self.window = min(self.lead + config.servo_lag * 1e-3, robot.dt)
        """s from a frame to the start of its command's sample window (L18): the latency d, plus the
        servo's lag tau with deviation L22; at most one period."""
        self.in_flight = config.transitions == "in-flight"
        """Deviation L21: the models take the command in flight as an input (:meth:`_in_flight`)."""
        self.dataset = Dataset(self.layout.dim(), in_flight=self.in_flight)
        self.tracker: PhaseTracker | None = None
        self._rng = np.random.default_rng(config.seed)
        self.acted: Acted | None = None
        self._observed: tuple[SensorFrame, int, Measurements] | None = None
        self.distance = 0.0
        self._predicted: tuple[SensorFrame, SensorFrame] | None = None
        """L26: the latest frame and the frame predicted from it for t + d."""
        self._sent = (np.zeros(4), np.zeros(4))
        """The actuator commands sent one and two steps ago (at rest before the first): the commands
        still acting when the next one goes out (L26's input)."""
        self._started: tuple[ControlStep, np.ndarray, np.ndarray] | None = None
        """With a latency: the last command's step, its task control, and the state when it started acting."""

    # --- models and the plan's thread ------------------------------------------------------------

    def set_models(self, models: dict) -> None:
        """``{"DS": TransitionModel, "SS": TransitionModel, ...}`` (any may be absent; other keys are
        the control source's own models)."""
        self.ahead.wait()
        self.models = dict(models)
        self.planners = {ph: PMPC(mdl, self.options).prepare() for ph, mdl in self.models.items()
                         if ph in (DS, SS)}

    @property
    def unpaired_steps(self) -> int:
        """Steps of a trial that yield no sample: 1 with L18's samples (the window of the trial's
        last command has not ended when the trial does), else 0."""
        return 1 if self.window and not self.in_flight else 0

    @property
    def plan_in_background(self) -> bool:
        """Plan ahead on a helper thread, not waited for (a robot's choice, deviation H8)."""
        return self.ahead.background

    @plan_in_background.setter
    def plan_in_background(self, on: bool) -> None:
        if on and self.window and not self.in_flight:
            raise ValueError("with a command latency the plan for step t+1 starts once frame t+1 is in "
                             "(deviation L18) and is needed at once: plan inline (plan_in_background off)")
        if bool(on) != self.ahead.background:
            self.ahead.close()
            self.ahead = ThreadedAhead() if on else InlineAhead()

    @property
    def plans_late(self) -> int:
        """Steps whose background plan was not done when their frame was read (they took u*)."""
        return self.ahead.late

    def wait_for_plans(self) -> None:
        self.ahead.wait()

    def close(self) -> None:
        """Stop the plan's helper thread (if one was started)."""
        self.ahead.close()

    @property
    def gait(self) -> GaitParams:
        """The gait at the speed for the distance walked (Fig. 10's alternating v_p)."""
        v_p = self.config.speed_at(self.distance)
        cached = self._gait
        if cached is None or cached[0] != v_p or cached[1] is not self.gait_base:
            cached = self._gait = (v_p, self.gait_base, self.gait_base.with_speed(v_p))
        return cached[2]

    # --- the trial ---------------------------------------------------------------------------------

    def begin_trial(self, frame: SensorFrame, trial: int) -> None:
        psi_w = [measure(frame, leg, self.robot).sup.psi_w for leg in (0, 1)]
        try:
            self.tracker = PhaseTracker.start(psi_w[0], psi_w[1], frame.F_foot, self.gait)
        except ValueError:
            # Interpretation L10: on rough ground the settled robot may stand on one foot only (the
            # rear foot over a lower tile): the gait starts in SS on the loaded foot.
            loaded = int(np.argmax(np.abs(frame.F_foot)))
            self.tracker = PhaseTracker(GaitPhase(SS, loaded), self.gait)
        self._rng = np.random.default_rng([self.config.seed, trial])
        self.ahead.wait()
        self.acted = self._observed = self._started = self._predicted = None
        self._sent = (np.zeros(4), np.zeros(4))
        self._trial = trial
        self.distance = 0.0
        for p in self.planners.values():
            p.reset()

    def state_vector(self, m: Measurements) -> np.ndarray:
        return self.layout.from_measurements(m).to_vector()

    def box_mode(self) -> str:
        """The control space a step is built with: the run's, and the state-aware box for "No pMPC"
        (its u* and the box an ablation of u* is clipped into)."""
        mode = self.config.control_space
        return "state-aware" if mode == "none" else mode

    def step_of(self, frame: SensorFrame, gait_phase: GaitPhase) -> ControlStep:
        """Step t of ``frame`` in ``gait_phase`` (:func:`eed.learning.step.control_step`). The frame
        :meth:`observe` measured last is not measured again when the support leg is the same."""
        seen = self._observed
        if seen is not None and seen[0] is frame and seen[1] == gait_phase.support:
            m = seen[2]
        else:
            m = measure(frame, gait_phase.support, self.robot)
        return control_step(frame, gait_phase, m, self.state_vector(m), layout=self.layout,
                            mode=self.box_mode(), delta=self.delta, robot=self.robot, gait=self.gait,
                            planner=self.planner_params)

    def box(self, s: ControlStep, width: float):
        """The state-aware box of step ``s`` with half-width ``width`` delta (options that widen it)."""
        return step_problem(s.phase, s.x, self.layout, s.rate, H=1, mode="state-aware",
                            delta=self.delta * width, robot=self.robot, gait=s.gait,
                            planner=self.planner_params, phi_sup_act=s.phi_sup_act, with_loss=False).box

    def act(self, frame: SensorFrame) -> np.ndarray:
        assert self.tracker is not None, "begin_trial() first"
        self.tracker.update(frame.F_foot)                                   # 1. phase and state
        s = self.step_of(self.acting_frame(frame), self.acting_phase(frame))
        plan, late = self.ahead.take()
        ctx = Context(self.models, self.explore, self._rng, self.delta, plan, self.box)
        choice = self.controls.choose(s, ctx)                               # 2. the control
        command = controller.command(s.frame, s.gait_phase, choice.u, robot=self.robot, gait=s.gait,
                                     measured=s.m)                          # 3. controller, clamp
        if self.on_command is not None:
            self.on_command(command.actuators)  # the ahead scheme: it can go out before the next plan
        self._sent = (np.array(command.actuators, dtype=float), self._sent[0])
        if self.in_flight:                                                  # 4. the ahead plan
            in_flight, measured = self._in_flight(s), self._measured_step(s, frame)
            self.acted = Acted(s, choice, command, plan, late, frame,
                               (measured.x, np.concatenate([in_flight, command.u])))
            self._plan_ahead(measured, command.u, in_flight)
        else:
            self.acted = Acted(s, choice, command, plan, late, frame)
            if not self.window:
                self._plan_ahead(s, command.u)
        return command.actuators

    def _in_flight(self, s: ControlStep) -> np.ndarray:
        """Deviation L21: the command in flight when step ``s``'s goes out (it acts over the first
        d ms of the period), as the task-space controls of step ``s``'s phase and support leg."""
        # Deviation: L21 -- the command in flight is a model input
        sent = self.acted.command.actuators if self.acted is not None else np.zeros(4)  # at rest before the first
        return controller.commanded_control(sent, s.gait_phase)

    def _measured_step(self, s: ControlStep, frame: SensorFrame) -> ControlStep:
        """Step ``s`` with the state of the frame as read (the model's input), where ``s`` was
        measured from a frame extrapolated to when its command acts (L19)."""
        if s.frame is frame:
            return s
        return dataclasses.replace(s, x=self.state_vector(measure(frame, s.support, self.robot)))

    def acting_frame(self, frame: SensorFrame) -> SensorFrame:
        """The frame u*, the holds and the box are computed from: the latest, or with ``predict =
        "constant-rate"`` the frame extrapolated to the moment the command acts (:mod:`eed.learning.timing`),
        with ``"learned"`` the frame predicted for that moment by the run's frame model
        (``models["FRAME"]``, option L26; L19's until it is fitted), with ``"constant-acceleration"``
        extrapolated at the rates and accelerations of the last two frames (option L27)."""
        how = self.config.predict
        if how == "none" or self.lead == 0.0:
            return frame
        if how == "learned":  # Deviation: L26 (option) -- the frame at t + d from a learned model
            model = self.models.get("FRAME")
            if model is not None:
                seen = self._predicted
                if seen is None or seen[0] is not frame:  # once per frame (L29 reads it too)
                    seen = self._predicted = (frame, model.predict(self.tracker.state, frame, *self._sent))
                return seen[1]
        if how == "constant-acceleration":  # Deviation: L27 (option) -- the hand-made control of L26
            return extrapolate_accelerating(frame, self.acted.measured if self.acted is not None else None,
                                            self.lead)
        # Deviation: L19 (option): the frame extrapolated to the moment the command acts
        return extrapolate(frame, self.lead)

    def acting_phase(self, frame: SensorFrame) -> GaitPhase:
        """The phase and roles the command is computed for: the tracker's (the latest frame's), or
        with ``predict_switch = "constant-rate"`` the phase the gait will be in when the command acts
        (:func:`eed.learning.timing.predicted_phase`), or with ``"learned"`` the phase the next frame
        will read by the run's switch classifier (``models["SWITCH"]``, option L24; the tracker's phase
        until it is fitted), or with ``"ds-duration"`` lift-off from the second DS step on and L23's
        touchdown (option L25, nothing learned), with ``"frame"`` the phase the switching rule reads in
        the foot forces the learned frame model predicts for that moment (option L28), with
        ``"learned-frame"`` L24's classifier also given the learned frame at t + d (option L29), with
        ``"learned-liftoff"`` L24's lift-off read at P > 0.15 (``model.LIFTOFF_THRESHOLD``) and L23's
        touchdown read in the frame the command is computed from (option L30), with ``"learned-liftoff-eval"`` as
        ``"learned"`` in the learning trials and as L30 in the evaluations (option L31). The tracker
        itself follows the measured forces."""
        how = self.config.predict_switch
        if how == "none" or self.lead == 0.0:
            return self.tracker.state
        previous = self.acted.measured if self.acted is not None else None
        if how == "frame":  # Deviation: L28 (option) -- the phase read in the learned frame's forces at t + d
            model = self.models.get("FRAME")
            return (self.tracker.state if model is None else
                    model.predicted_phase(self.tracker.state, frame, *self._sent, self.gait))
        if how == "learned-liftoff-eval":  # Deviation: L31 (option) -- learning trials as L24, evaluations as L30
            how = "learned" if self.explore else "learned-liftoff"
        if how in ("learned", "learned-frame"):  # Deviation: L24 (option) -- the next frame's phase, learned
            model = self.models.get("SWITCH")
            if model is None:
                return self.tracker.state
            # Deviation: L29 (option) -- the classifier also reads the learned frame at t + d
            ahead = self.acting_frame(frame) if how == "learned-frame" else None
            return model.predicted_phase(self.tracker.state, frame, previous, self.robot, self.gait, ahead)
        state = self.tracker.state
        if how == "learned-liftoff" and state.phase == DS:  # Deviation: L30 (option) -- a late lift-off costs more
            model = self.models.get("SWITCH")
            return state if model is None else model.predicted_phase(
                state, frame, previous, self.robot, self.gait, liftoff_threshold=model.LIFTOFF_THRESHOLD)
        if how == "ds-duration" and state.phase == DS:  # Deviation: L25 (option) -- DS lasts 1-3 steps
            return GaitPhase(SS, state.swing) if self.tracker.steps_in_phase >= 1 else state
        # Deviation: L23 (option) -- the phase switch predicted to the moment the command acts (L30: the
        # touchdown read in the frame the command is computed from)
        ahead = self.acting_frame(frame) if how == "learned-liftoff" else None
        return predicted_phase(state, frame, previous, self.lead, self.robot, self.gait, ahead=ahead)

    def _plan_ahead(self, s: ControlStep, u, in_flight=None) -> None:
        """Sec. III-D: plan the next step from ``p(f(s.x, u))``, ``u`` the control acting from ``s.x``
        (``p(f(s.x, [in_flight, u]))`` with the command in flight as a model input, L21)."""
        if self.models.get(s.phase) is not None and self.controls.plans(s):
            until = self.plan_until() if self.plan_until is not None else None
            planner = self.planners[s.phase]
            self.ahead.start(lambda submitted=None: plan_ahead(
                planner, s, u, lambda mu: self._horizon_problem(s, mu), until, submitted, in_flight))

    def _horizon_problem(self, s: ControlStep, mu):
        """The plan's loss and boxes over the horizon from the predicted state ``mu`` (Eq. 21 / 23,
        24-30), with step ``s``'s gait and support-leg rate."""
        return step_problem(s.phase, mu, self.layout, s.rate, H=self.options.H, mode=self.config.control_space,
                            delta=self.delta, robot=self.robot, gait=s.gait, planner=self.planner_params)

    def observe(self, next_frame: SensorFrame) -> dict:
        """Store ``(x_t, u_t, x_{t+1})`` (x_{t+1} with the support leg of step t) and return the
        record of step t."""
        a = self.acted
        assert a is not None, "act() first"
        s = a.step
        m_next = measure(next_frame, s.support, self.robot)
        self._observed = (next_frame, s.support, m_next)
        if self.window and not self.in_flight:
            self._observe_late(a, next_frame)
        else:
            x_next = self.state_vector(m_next)
            crossed = transition(self.tracker.state, next_frame.F_foot, s.gait)[0] != s.gait_phase
            if self.in_flight:  # L21: (x_t, [u_{t-1}, u_t], x_{t+1}) at the frames
                x_t, c_t = a.sample_start
                self.dataset.buffer(s.phase).add(x_t, c_t, x_next, crossed, self._trial)
            else:
                self.dataset.buffer(s.phase).add(s.x, a.command.u, x_next, crossed, self._trial)
        return self._record(a, m_next)

    def _observe_late(self, a: Acted, next_frame: SensorFrame) -> None:
        """With a latency d, deviation L18: the state x(t + d) at which step t's command starts acting
        (x(t + d + tau) with the servo's lag tau, L22),
        in hindsight between frames t and t+1, ends the previous command's transition and starts
        this one's; the ahead plan for step t+1 starts from ``p(f(x(t + d), u_t))``."""
        s, f = a.step, self.window / self.robot.dt
        # Deviation: L18 -- the sample runs from when its command starts acting to when it stops
        # Deviation: L22 -- "acting": when the servo answers it, d + tau (``window``)
        at = interpolate(a.measured, next_frame, f)
        x_at = self.state_vector(measure(at, s.support, self.robot))
        started = self._started
        if started is not None:
            prev, u_prev, x_prev = started
            x_end = x_at if prev.support == s.support else self.state_vector(measure(at, prev.support, self.robot))
            self.dataset.buffer(prev.phase).add(x_prev, u_prev, x_end, prev.gait_phase != s.gait_phase, self._trial)
        self._started = (s, a.command.u, x_at)
        self._plan_ahead(dataclasses.replace(s, x=x_at), a.command.u)

    def com_from_support(self, frame: SensorFrame) -> tuple[float, float]:
        """``(P_z, P_x_dot)`` of the CoM from the current support leg (Table I), for Sec. III-D."""
        seen, support = self._observed, self.tracker.support if self.tracker else 0
        m = seen[2] if seen is not None and seen[0] is frame and seen[1] == support else \
            measure(frame, support, self.robot)
        return m.P_z, m.P_x_dot

    def _record(self, a: Acted, m_next: Measurements) -> dict:
        """Step t's record: what the trial log keeps and the live view shows."""
        s, plan, D = a.step, a.plan, self.layout.dim()
        u = a.command.u
        tracked = self.tracker.state  # step t's, as measured (the step's own phase may be predicted: L23, L24)
        rec = {"phase": 0 if s.phase == DS else 1, "support": s.support, "x": s.x,
               "tracked": np.array([0 if tracked.phase == DS else 1, tracked.support]),
               "u": np.pad(u[:2], (0, 2 - u[:2].size)), "E": s.m.E.copy(),
               "E_star": energy.target_energy(self.robot, self.gait),
               "source": SOURCES.index(a.choice.source), "u_star": _padded(s.u_star),
               "box_lo": _padded(a.choice.lo), "box_hi": _padded(a.choice.hi),
               "swing_ref": _padded(s.problem.reference if s.problem.reference is not None else []),
               "evaluation": not self.explore, "frame": frame_vector(a.measured),
               "plan_ms": np.nan, "plan_evals": 0, "plan_hit_bound": False,
               "pred_E_mean": np.full(4, np.nan), "pred_E_std": np.full(4, np.nan),
               "pred_x_mean": np.full(D, np.nan), "pred_x_var": np.full(D, np.nan),
               "plan_means": np.full((self.options.H + 1, D), np.nan),
               "plan_vars": np.full((self.options.H + 1, D), np.nan)}
        rec.update(self.ahead.record(a.late))
        if (plan is not None and a.choice.source == "plan" and plan.phase == s.phase
                and plan.support == s.support):  # this step's control came from that plan
            var = np.diagonal(plan.covs, axis1=1, axis2=2)
            rec.update(plan_ms=plan.elapsed * 1e3, plan_evals=plan.evaluations, plan_hit_bound=plan.hit_bound,
                       pred_x_mean=plan.means[0], pred_x_var=var[0].copy(), plan_means=plan.means,
                       plan_vars=var.copy())
            # Fig. 6: the model's prediction of this step's state (made one step earlier), energies only
            if "E_g" in self.layout.names():
                idx = [self.layout.index(n) for n in ("E_g", "E_R", "E_T", "E_S")]
                rec["pred_E_mean"] = plan.means[0][idx]
                rec["pred_E_std"] = np.sqrt(np.maximum(var[0][idx], 0.0))
        return rec
