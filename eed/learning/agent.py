"""The walking agent: one 40 Hz step of the MBRL process of Fig. 4 (Sec. III-D, IV-C).

Per step t the agent

1. updates the gait phase from the foot forces (Sec. IV-C1) and measures the robot with the current
   support leg (:func:`eed.states.measure`), giving the state x_t of the chosen formulation;
2. picks the control u_t of the current phase (Eq. 20 in DS, Eq. 22 in SS):
   * the *ahead* plan made at t-1 for this step, if it was made for this phase and support leg;
   * otherwise (first step of a phase, no model yet, or "No pMPC") the theoretical control u* of
     Eq. (26)-(28) -- during the first trial, before any model exists, a uniform draw from the
     state-aware box instead (exploration, see ``explore``);
3. maps u_t and the PD holds of the other task variables to four actuator commands (the controller,
   then THE clamp);
4. plans ahead (Sec. III-D): predicts p(x_{t+1}) = f_M(x_t, u_t) with this phase's model (Eq. 1),
   builds the control space (Eq. 24-30) and the loss (Eq. 21 / 23) from that prediction and solves
   Eq. (2) from it; the first control is kept for step t+1.

After the robot has moved, :meth:`observe` stores the transition ``(x_t, u_t, x_{t+1})`` with x_{t+1}
measured with the *same* support leg as x_t, and returns the step's log record.

On a robot (``plan_in_background``, set by :func:`eed.learning.trial.run_trial` from the robot's
attribute of that name) step 4 runs on a helper thread while the loop waits for the next frame, so
that a plan slowed past the next frame never delays that frame's command: the loop does not wait
for it, and that step takes u* (``plans_late`` counts them; the plan stops at its deadline,
``plan_until``). The simulator plans in the loop's thread, so its runs stay deterministic.
"""

from __future__ import annotations

import concurrent.futures
import time
from dataclasses import dataclass

import numpy as np

from eed import energy, kinematics
from eed.gait import controller
from eed.gait.phases import DS, SS, GaitPhase, PhaseTracker
from eed.gait.problem import step_box, step_problem
from eed.learning.config import LearnConfig
from eed.learning.dataset import Dataset
from eed.model.lookahead import LookaheadModel
from eed.model.transition import TransitionModel
from eed.observation import SensorFrame, leg_slice
from eed.params import GaitParams, PlannerParams, RobotParams
from eed.planner.losses import SaturatingLoss
from eed.planner.pmpc import PMPC, PMPCOptions
from eed.states import STATE_FORMULATIONS, Measurements, measure

PHASE_U = {DS: 1, SS: 2}
LOOK = "LOOK"
"""Key of the DS lookahead model (deviation L14) in the agent's models, beside "DS" and "SS"."""


@dataclass
class _Pending:
    """The ahead plan made at step t for step t+1."""

    phase: str
    support: int
    u: np.ndarray
    means: np.ndarray
    covs: np.ndarray
    hit_bound: bool
    evaluations: int
    elapsed: float
    waited: float = 0.0
    """A background plan's time between being handed over and starting (s)."""


def _late_plan_fields(job: concurrent.futures.Future | None) -> dict:
    """The log fields of a step whose background plan was late (``job``, or None: it was not):
    ``plan_late``, and -- if the late plan has ended by the time the step is logged -- how long it
    waited to start and ran (ms) and its evaluations (NaN / -1 while it runs or if it never ran)."""
    fields = {"plan_late": job is not None, "late_plan_wait_ms": np.nan, "late_plan_ms": np.nan,
              "late_plan_evals": -1}
    if job is not None and job.done() and not job.cancelled() and job.exception() is None:
        p = job.result()
        if p is not None:
            fields.update(late_plan_wait_ms=1e3 * p.waited, late_plan_ms=1e3 * p.elapsed,
                          late_plan_evals=p.evaluations)
    return fields


FRAME_FIELDS = ("theta_act (4)", "theta_spr (4)", "theta_act_dot (4)", "theta_spr_dot (4)",
                "theta_T", "theta_T_dot", "F_foot (2)")
"""Layout of the logged ``frame`` vector (20 values): the raw sensor frame of step t."""


def frame_vector(frame: SensorFrame) -> np.ndarray:
    """The raw readings of a sensor frame as one vector (``FRAME_FIELDS``), for offline re-analysis
    of a run in any state formulation."""
    return np.concatenate([frame.theta_act, frame.theta_spr, frame.theta_act_dot, frame.theta_spr_dot,
                           [frame.theta_T, frame.theta_T_dot], frame.F_foot])


def frame_from_vector(v, t: float = 0.0) -> SensorFrame:
    """The inverse of :func:`frame_vector` (the time is not logged in it: ``t``)."""
    v = np.asarray(v, dtype=float)
    if v.shape != (20,):
        raise ValueError(f"a frame vector has 20 values ({', '.join(FRAME_FIELDS)}), got shape {v.shape}")
    return SensorFrame(t=float(t), theta_act=v[0:4].copy(), theta_spr=v[4:8].copy(), theta_act_dot=v[8:12].copy(),
                       theta_spr_dot=v[12:16].copy(), theta_T=float(v[16]), theta_T_dot=float(v[17]),
                       F_foot=v[18:20].copy())


class WalkingAgent:
    """Phase tracking, energy state, ahead pMPC and controller for one robot (see module docstring)."""

    def __init__(self, config: LearnConfig, models: dict[str, TransitionModel] | None = None, *,
                 robot: RobotParams = RobotParams(), gait: GaitParams = GaitParams(),
                 planner: PlannerParams = PlannerParams(), pmpc_options: PMPCOptions | None = None,
                 delta: float | None = None, explore: bool = True):
        self.config, self.robot, self.planner_params = config, robot, planner
        self.gait_base = gait
        self._gait: tuple | None = None
        self.layout = STATE_FORMULATIONS[config.state]
        self.delta = planner.delta_sim if delta is None else delta
        self.explore = explore
        self.options = pmpc_options or PMPCOptions(H=planner.H)
        self.plan_in_background = False
        """Plan ahead on a helper thread, not waited for (a robot's choice; module docstring)."""
        self.plans_late = 0
        """Steps whose background plan was not done when their frame was read (they took u*)."""
        self._plan_job: concurrent.futures.Future | None = None
        self._plan_pool: concurrent.futures.ThreadPoolExecutor | None = None
        self._late_jobs: list[concurrent.futures.Future] = []
        self.models: dict[str, TransitionModel | LookaheadModel] = {}
        self.set_models(models or {})
        self.on_command = None
        """Called with this step's command as soon as it is known, before the ahead plan: a robot
        sends it then (``HardwareEnv.send_now``), so the plan's time is not in the command's latency."""
        self.plan_until = None
        """Returns the ``time.monotonic()`` by which the ahead plan must end, or None: a robot's
        (``HardwareEnv.plan_until``: before its next frame is due), so that a step slowed before
        its plan gives the plan less time instead of delaying the next frame."""
        self.dataset = Dataset(self.layout.dim(), 3 if config.ss_torso_control else 2)
        self.tracker: PhaseTracker | None = None
        self._rng = np.random.default_rng(config.seed)
        self._last: dict | None = None
        self._pending: _Pending | None = None
        self._measured_last: tuple[SensorFrame, int, Measurements] | None = None
        self.distance = 0.0

    # --- model handling --------------------------------------------------------------------------

    def set_models(self, models: dict) -> None:
        """``{"DS": TransitionModel, "SS": TransitionModel, "LOOK": LookaheadModel}`` (any may be absent)."""
        self.wait_for_plans()
        self.models = dict(models)
        self.planners = {ph: PMPC(mdl, self.options).prepare() for ph, mdl in self.models.items()
                         if ph in (DS, SS)}

    @property
    def gait(self) -> GaitParams:
        """The gait at the speed for the distance walked (Fig. 10's alternating v_p); the same object
        while the speed stays (a control step asks for it several times)."""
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
        self.wait_for_plans()
        self._pending = None
        self._last = None
        self._trial = trial
        self.distance = 0.0
        for p in self.planners.values():
            p.reset()

    def state_vector(self, m: Measurements) -> np.ndarray:
        return self.layout.from_measurements(m).to_vector()

    def measure(self, frame: SensorFrame, support: int) -> Measurements:
        """:func:`eed.states.measure` of ``frame`` with leg ``support`` as the support leg, remembered
        for the last frame: a control step measures the same frame with the same support leg up to
        four times (:meth:`observe`, :meth:`com_from_support`, :meth:`act`, the controller), and on a
        robot that is a millisecond of the 25 ms period. The frame is recognised by identity (it is
        frozen, and the reference held here keeps its identity from being reused)."""
        last = self._measured_last
        if last is not None and last[0] is frame and last[1] == support:
            return last[2]
        m = measure(frame, support, self.robot)
        self._measured_last = (frame, support, m)
        return m

    def com_from_support(self, frame: SensorFrame) -> tuple[float, float]:
        """``(P_z, P_x_dot)`` of the CoM from the current support leg (Table I), for Sec. III-D."""
        support = self.tracker.support if self.tracker else 0
        m = self.measure(frame, support)
        return m.P_z, m.P_x_dot

    def measured(self, frame: SensorFrame, gp: GaitPhase) -> tuple[Measurements, np.ndarray, float, float]:
        """What a step's problem is built from: the measurements with this phase's support leg, the
        state vector, the support leg's world rotation rate (it forecasts the SS references,
        deviation G5) and the support leg's actuator-side phi (the DS knee guard)."""
        m = self.measure(frame, gp.support)
        rate = m.sup.psi_dot + frame.theta_T_dot
        phi_act = float(kinematics.task_from_local(*frame.theta_act[leg_slice(gp.support)],
                                                   self.robot.theta_knee)[0])
        return m, self.state_vector(m), rate, phi_act

    def _problem(self, phase: str, x, rate: float, mode: str, H: int, phi_sup_act=None, width: float = 1.0,
                 gait: GaitParams | None = None):
        """Loss (Eq. 21 / 23) and control space (Eq. 24-30) of a plan starting from state x; ``width``
        scales the box's half-width delta (deviation L15); ``gait``: the gait of the step the plan
        follows (a plan on the helper thread gets it from the loop's thread), :attr:`gait` if None."""
        return step_problem(phase, x, self.layout, rate, H=H, mode=mode, delta=self.delta * width,
                            robot=self.robot, gait=self.gait if gait is None else gait,
                            planner=self.planner_params,
                            phi_sup_act=phi_sup_act, torso_weight=self.config.ss_torso_weight,
                            torso_control=self.config.ss_torso_control)

    def _box(self, phase: str, x, rate: float, mode: str, phi_sup_act=None, width: float = 1.0):
        """The control space of :meth:`_problem` for this step only (H = 1), without its loss: what
        the command needs before it goes out."""
        return step_box(phase, x, self.layout, rate, H=1, mode=mode, delta=self.delta * width,
                        robot=self.robot, gait=self.gait, planner=self.planner_params,
                        phi_sup_act=phi_sup_act, torso_control=self.config.ss_torso_control)

    def act(self, frame: SensorFrame) -> np.ndarray:
        assert self.tracker is not None, "begin_trial() first"
        self.tracker.update(frame.F_foot)
        gp: GaitPhase = self.tracker.state
        m, x, rate, phi_act = self.measured(frame, gp)
        mode = self.config.control_space
        # this step's box, from the measured state (its first row bounds this step's control)
        box_now = self._box(gp.phase, x, rate, "state-aware" if mode == "none" else mode, phi_act)
        lo, hi = box_now.lo[0], box_now.hi[0]
        u_star = np.clip(box_now.u_star[0], lo, hi)
        pending, late = self._take_pending()
        model = self.models.get(gp.phase)
        plans_here = gp.phase in self.config.planned_phases()  # Deviation: L8 (option)
        # Deviation: L14 (option): the DS kick comes from the learned lookahead model, chosen now
        look = gp.phase == DS and self.config.ds_lookahead > 0 and plans_here
        if look:
            model = self.models.get(LOOK)
            if self.config.look_width != 1.0 and mode == "state-aware":
                # Deviation: L15 (option): the kick is searched, and dithered, in u* +- w_L delta
                wide = self._box(gp.phase, x, rate, mode, phi_act, self.config.look_width)
                lo, hi = wide.lo[0], wide.hi[0]
        if mode == "none":
            u, source = u_star, "u*"
            if gp.phase == DS and self.config.ustar_kick_offset:
                # Deviation: L16 (ablation): a fixed offset from u*, in the state-aware box (widened to
                # u* +- |c_k| delta when |c_k| > 1), no learning
                c = self.config.ustar_kick_offset
                if abs(c) > 1.0:
                    wide = self._box(gp.phase, x, rate, "state-aware", phi_act, abs(c))
                    lo, hi = wide.lo[0], wide.hi[0]
                u = np.clip(u_star + c * self.delta, lo, hi)
        elif look and model is not None:
            if self.explore and self.config.look_explore > 0.0 and self._rng.random() < self.config.look_explore:
                # Deviation: L17 (option): a uniform kick in the box, so the data cover all of it
                u, source = self._rng.uniform(lo, hi), "explore"
            else:
                u, source = self._lookahead_kick(model, x, lo, hi, u_star)
        elif not look and pending is not None and pending.phase == gp.phase and pending.support == gp.support:
            u, source = np.clip(pending.u, lo, hi), "plan"
        elif model is None and self.explore and plans_here:
            u, source = self._rng.uniform(lo, hi), "explore"
        else:
            u, source = u_star, "u*"
        if (self.explore and self.config.explore_noise > 0.0 and mode != "none" and plans_here
                and source != "explore"):
            # Deviation: L11 (option): dither the learning trials' controls so that u is not a function
            # of x in the data (the model can then tell the control's effect from the state's)
            half = self.config.explore_noise * self.delta
            u = np.clip(u + self._rng.uniform(-half, half, size=u.shape), lo, hi)
        command = controller.control(frame, gp, u, robot=self.robot, gait=self.gait, measured=m)
        if self.on_command is not None:
            # Sec. III-D's ahead scheme: this step's control was planned one step ago, so it can go
            # out before the next plan is computed
            self.on_command(command)
        # the control actually commanded, after the clamp, in task space (what the model learns from)
        u_real = self._realised(command, gp)
        plans = model is not None and mode != "none" and plans_here and not look
        # when the plan must end, read now that this step's command has left (a robot's next frame)
        until = self.plan_until() if plans and self.plan_until is not None else None
        if plans and self.plan_in_background:
            # Deviation: H8 -- on a robot the plan runs on a helper thread and is never waited for
            self._pending = None
            # the gait is read here: the loop changes the distance (alternating v_p) while it plans
            self._plan_job = self._pool().submit(self._plan_ahead, gp, x, u_real, mode, rate, until,
                                                 time.perf_counter(), self.gait)
        else:
            self._pending = self._plan_ahead(gp, x, u_real, mode, rate, until) if plans else None
        self._last = {"x": x, "u": u_real, "phase": gp.phase, "support": gp.support, "E": m.E.copy(),
                      "source": source, "pending": pending, "frame": frame_vector(frame), "late": late}
        return command

    # --- the plan on a helper thread (a robot's) ------------------------------------------------

    def _pool(self) -> concurrent.futures.ThreadPoolExecutor:
        """One helper thread, started at the first plan (on a robot, after the loop went real-time:
        :func:`hardware.realtime.enter_realtime` puts threads started then below the loop)."""
        if self._plan_pool is None:
            self._plan_pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="eed-plan")
        return self._plan_pool

    def _check_late_jobs(self) -> None:
        """Raise if a late plan (left running, not waited for) has failed; forget those that ended.
        Only the loop's thread looks at the jobs, so nothing is shared with the helper thread."""
        running = []
        for job in self._late_jobs:
            if not job.done():
                running.append(job)
            elif not job.cancelled() and job.exception() is not None:
                self._late_jobs = [j for j in self._late_jobs if not j.done()]
                raise RuntimeError("the background ahead plan failed") from job.exception()
        self._late_jobs = running

    def _take_pending(self) -> tuple[_Pending | None, concurrent.futures.Future | None]:
        """``(plan, late)``: the ahead plan for this step -- the background plan if it is done, or
        the one made in this thread -- and the background plan's job if it was not done yet (then
        the plan is None: it is not waited for; :meth:`observe` reports how long it took)."""
        self._check_late_jobs()
        job, self._plan_job = self._plan_job, None
        if job is None:
            return self._pending, None
        if job.done():
            if job.exception() is not None:
                raise RuntimeError("the background ahead plan failed") from job.exception()
            return job.result(), None
        if not job.cancel():  # not started yet (behind a slow one): it never will be
            self._late_jobs.append(job)  # running: it ends at its deadline, and is checked later
        self.plans_late += 1
        return None, job

    def wait_for_plans(self) -> None:
        """Wait until the helper thread has finished every plan given to it (before the models or
        the planners change), and raise if one failed."""
        if self._plan_pool is not None:
            self._plan_pool.submit(lambda: None).result()
        job, self._plan_job = self._plan_job, None
        if job is not None:
            self._late_jobs.append(job)
        self._check_late_jobs()

    def close(self) -> None:
        """Stop the helper thread (if one was started)."""
        if self._plan_pool is not None:
            self._plan_pool.shutdown(wait=True)
            self._plan_pool = None
        job, self._plan_job = self._plan_job, None
        if job is not None:
            self._late_jobs.append(job)
        self._check_late_jobs()

    def _lookahead_kick(self, model: LookaheadModel, x, lo, hi, u_star) -> tuple[np.ndarray, str]:
        """Deviation L14: the best of the model's candidate kicks in this step's box [lo, hi], planned
        from the measured state (no ahead step: a 25-row prediction takes well under a millisecond);
        u* if the prediction fails."""
        try:
            return np.array([model.choose(x, float(lo[0]), float(hi[0]), self.config.look_risk)]), "plan"
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            return u_star, "u*"

    def _realised(self, command: np.ndarray, gp: GaitPhase) -> np.ndarray:
        sl_sup = slice(2 * gp.support, 2 * gp.support + 2)
        sl_swg = slice(2 * gp.swing, 2 * gp.swing + 2)
        phi_sup_dot, _ = kinematics.task_rates_from_local(*command[sl_sup])
        phi_swg_dot, psi_swg_dot = kinematics.task_rates_from_local(*command[sl_swg])
        if gp.phase == DS:
            return np.array([phi_sup_dot])
        if self.config.ss_torso_control:  # Deviation: L13 (option): the support hip is a control too
            return np.array([phi_swg_dot, psi_swg_dot, kinematics.task_rates_from_local(*command[sl_sup])[1]])
        return np.array([phi_swg_dot, psi_swg_dot])

    def _plan_ahead(self, gp: GaitPhase, x, u, mode: str, rate: float,
                    until: float | None = None, submitted: float | None = None,
                    gait: GaitParams | None = None) -> _Pending | None:
        """Sec. III-D: predict p(x_{t+1}) under u_t (Eq. 1) and solve Eq. (2) from it, ending by
        ``until`` (``time.monotonic()``; None: only the planner's own limits). ``submitted``: the
        ``time.perf_counter()`` at which a background plan was handed over (its wait is kept);
        ``gait``: the step's gait, read in the loop's thread (None: :attr:`gait`)."""
        t0 = time.perf_counter()
        model = self.models[gp.phase]
        try:
            mu1, S1 = model.step(x, np.zeros((x.size, x.size)), u)
            problem = self._problem(gp.phase, mu1, rate, mode, self.options.H, gait=gait)
        except (ValueError, KeyError, np.linalg.LinAlgError, FloatingPointError):
            return None  # a prediction outside the state's valid range: no plan, u* next step
        loss = SaturatingLoss(problem.loss.weights, problem.loss.C, problem.loss.a)
        plan = self.planners[gp.phase].plan(mu1, S1, loss, problem.box.lo, problem.box.hi, until=until)
        return _Pending(phase=gp.phase, support=gp.support, u=plan.u[0].copy(), means=plan.means,
                        covs=plan.covs, hit_bound=bool(np.any(plan.hit_bound[0])),
                        evaluations=plan.evaluations, elapsed=time.perf_counter() - t0,
                        waited=t0 - submitted if submitted is not None else 0.0)

    def observe(self, next_frame: SensorFrame) -> dict:
        """Store ``(x_t, u_t, x_{t+1})`` (x_{t+1} with the support leg of step t) and return the log
        record of step t."""
        last = self._last
        assert last is not None, "act() first"
        m_next = self.measure(next_frame, last["support"])
        x_next = self.state_vector(m_next)
        crossed = self.tracker is not None and (
            GaitPhase(last["phase"], last["support"]) != self._peek_phase(next_frame))
        self.dataset.buffer(last["phase"]).add(last["x"], last["u"], x_next, crossed, self._trial)
        rec = {"phase": 0 if last["phase"] == DS else 1, "support": last["support"], "x": last["x"],
               "u": np.pad(last["u"][:2], (0, 2 - last["u"][:2].size)), "E": last["E"],
               "E_star": energy.target_energy(self.robot, self.gait),
               "source": {"plan": 0, "u*": 1, "explore": 2}[last["source"]]}
        nan4, nanD = np.full(4, np.nan), np.full(self.layout.dim(), np.nan)
        rec.update(plan_ms=np.nan, plan_evals=0, plan_hit_bound=False, pred_E_mean=nan4,
                   pred_E_std=nan4, pred_x_mean=nanD, pred_x_var=nanD, frame=last["frame"])
        if self.plan_in_background:
            rec.update(_late_plan_fields(last["late"]))
        pend = last["pending"]
        if pend is not None and last["source"] == "plan":
            rec.update(plan_ms=pend.elapsed * 1e3, plan_evals=pend.evaluations,
                       plan_hit_bound=pend.hit_bound, pred_x_mean=pend.means[0],
                       pred_x_var=np.diag(pend.covs[0]).copy())
            # Fig. 6: the model's prediction of this step's state (made one step earlier), energies only
            if "E_g" in self.layout.names():
                idx = [self.layout.index(n) for n in ("E_g", "E_R", "E_T", "E_S")]
                rec["pred_E_mean"] = pend.means[0][idx]
                rec["pred_E_std"] = np.sqrt(np.maximum(np.diag(pend.covs[0])[idx], 0.0))
        return rec

    def _peek_phase(self, frame: SensorFrame) -> GaitPhase:
        from eed.gait.phases import transition
        return transition(self.tracker.state, frame.F_foot, self.gait)[0]
