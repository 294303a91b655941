"""The ahead scheme of Sec. III-D: after step t's command has gone out, plan step t+1.

:func:`plan_ahead` predicts ``p(x_{t+1}) = f_M(x_t, u_t)`` with the phase's model (Eq. 1), builds
the loss (Eq. 21 / 23) and the control space (Eq. 24-30) from that prediction and solves Eq. (2)
from it; the first control is the plan for step t+1 (:class:`Plan`).

Where the plan runs is the loop's choice, behind one interface (``start`` a plan, ``take`` the plan
for this step):

* :class:`InlineAhead`: in the loop's thread (a simulation: deterministic for a seed);
* :class:`ThreadedAhead`: on a helper thread, never waited for (a robot, deviation H8): a plan not
  done when the next frame is read is late, and that step takes u*; the late plan runs on to its
  deadline and is reported in the step's record.

:func:`planner_options`: on hardware the plan ends by a wall-clock deadline (interpretation L9).
"""

from __future__ import annotations

import concurrent.futures
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from eed.learning.step import ControlStep
from eed.planner.losses import SaturatingLoss
from eed.planner.pmpc import PMPC, PMPCOptions

HARDWARE_PLAN_DEADLINE = 0.015
"""s: how long the ahead plan may take on a robot. The plan runs after the step's command has left
and must end before the next frame arrives, 25 ms after the last: the step before it (frame read ->
command sent) took 2.4 ms (median) to 4.8 ms (p99), the log encoding after the send about 1 ms,
and the bookkeeping after the plan under 1 ms (emulator, 180 s runs). With the 20 ms of
``PMPCOptions`` the cycle passed 25 ms whenever a plan used its whole budget: 112 deadline misses
in a run of 7 398 steps (hardware/README.md)."""


def planner_options(hardware: bool) -> PMPCOptions:
    """pMPC settings of a run. Interpretation L9: on hardware the plan must be ready within the
    control period (``HARDWARE_PLAN_DEADLINE``); a simulation has no real-time clock, so there only the
    evaluation cap ends a plan and a seed gives the same run however loaded the machine is."""
    if hardware:
        return PMPCOptions(deadline=HARDWARE_PLAN_DEADLINE)
    return PMPCOptions(deadline=math.inf)


@dataclass
class Plan:
    """The ahead plan made at step t for step t+1."""

    phase: str
    support: int
    u: np.ndarray
    """The first planned control, for step t+1."""
    means: np.ndarray
    """Predicted state means (H+1, D): row 0 is x_hat_{t+1}, rows 1..H the steps after it."""
    covs: np.ndarray
    hit_bound: bool
    evaluations: int
    elapsed: float
    waited: float = 0.0
    """A background plan's time between being handed over and starting (s)."""


def plan_ahead(planner: PMPC, s: ControlStep, u, problem_at: Callable, until: float | None = None,
               submitted: float | None = None, in_flight=None) -> Plan | None:
    """Sec. III-D from step ``s`` under its commanded control ``u``: ``problem_at(mu)`` gives the
    planning problem (loss and boxes over the horizon) from the predicted state ``mu``. Ends by
    ``until`` (``time.monotonic()``; None: the planner's own limits). None when the prediction
    leaves the state's valid range (the next step then takes u*, interpretation L3).
    ``in_flight``: the command that acted before ``u`` over the first part of the period, for a
    model that takes it as input (deviation L21): the prediction is ``f(x_t, [in_flight, u])`` and
    ``u`` is in flight when the planned u_1 is issued."""
    t0 = time.perf_counter()
    D = s.x.size
    first = u if in_flight is None else np.concatenate([in_flight, u])
    try:
        mu1, S1 = planner.model.step(s.x, np.zeros((D, D)), first)
        problem = problem_at(mu1)
    except (ValueError, KeyError, np.linalg.LinAlgError, FloatingPointError):
        return None
    loss = SaturatingLoss(problem.loss.weights, problem.loss.C, problem.loss.a)
    plan = planner.plan(mu1, S1, loss, problem.box.lo, problem.box.hi, until=until,
                        in_flight=None if in_flight is None else u)
    return Plan(phase=s.phase, support=s.support, u=plan.u[0].copy(), means=plan.means, covs=plan.covs,
                hit_bound=bool(np.any(plan.hit_bound[0])), evaluations=plan.evaluations,
                elapsed=time.perf_counter() - t0, waited=t0 - submitted if submitted is not None else 0.0)


class InlineAhead:
    """The ahead plan in the loop's thread: ``start`` runs it, ``take`` hands it to the next step."""

    background = False

    def __init__(self) -> None:
        self._plan: Plan | None = None
        self.late = 0

    def start(self, job: Callable[..., Plan | None]) -> None:
        self._plan = job()

    def take(self) -> tuple[Plan | None, None]:
        """``(plan for this step or None, None)``: an inline plan is never late."""
        plan, self._plan = self._plan, None
        return plan, None

    def record(self, late) -> dict:
        return {}

    def wait(self) -> None:
        """Nothing runs when the loop does not."""

    def close(self) -> None:
        self._plan = None


class ThreadedAhead:
    """Deviation H8: the ahead plan on one helper thread, not waited for (module docstring)."""

    background = True

    def __init__(self) -> None:
        self._job: concurrent.futures.Future | None = None
        self._pool: concurrent.futures.ThreadPoolExecutor | None = None
        self._late: list[concurrent.futures.Future] = []
        self.late = 0
        """Steps whose plan was not done when their frame was read (they took u*)."""

    def _executor(self) -> concurrent.futures.ThreadPoolExecutor:
        """One helper thread, started at the first plan (on a robot, after the loop went real-time:
        :func:`hardware.realtime.enter_realtime` puts threads started then below the loop)."""
        if self._pool is None:
            self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="eed-plan")
        return self._pool

    def start(self, job: Callable[..., Plan | None]) -> None:
        self._job = self._executor().submit(job, submitted=time.perf_counter())

    def _check_late(self) -> None:
        """Raise if a late plan (left running, not waited for) has failed; forget those that ended.
        Only the loop's thread looks at the jobs, so nothing is shared with the helper thread."""
        running = []
        for job in self._late:
            if not job.done():
                running.append(job)
            elif not job.cancelled() and job.exception() is not None:
                self._late = [j for j in self._late if not j.done()]
                raise RuntimeError("the background ahead plan failed") from job.exception()
        self._late = running

    def take(self) -> tuple[Plan | None, concurrent.futures.Future | None]:
        """``(plan, late)``: the plan for this step if it is done, else ``(None, its job)``: it is not
        waited for, and :meth:`record` reports how long it took."""
        self._check_late()
        job, self._job = self._job, None
        if job is None:
            return None, None
        if job.done():
            if job.exception() is not None:
                raise RuntimeError("the background ahead plan failed") from job.exception()
            return job.result(), None
        if not job.cancel():  # not started yet (behind a slow one): it never will be
            self._late.append(job)  # running: it ends at its deadline, and is checked later
        self.late += 1
        return None, job

    def record(self, late: concurrent.futures.Future | None) -> dict:
        """The log fields of a step whose plan was late (``late``, or None: it was not):
        ``plan_late``, and -- if the late plan has ended by the time the step is logged -- how long it
        waited to start and ran (ms) and its evaluations (NaN / -1 while it runs or if it never ran)."""
        fields = {"plan_late": late is not None, "late_plan_wait_ms": np.nan, "late_plan_ms": np.nan,
                  "late_plan_evals": -1}
        if late is not None and late.done() and not late.cancelled() and late.exception() is None:
            p = late.result()
            if p is not None:
                fields.update(late_plan_wait_ms=1e3 * p.waited, late_plan_ms=1e3 * p.elapsed,
                              late_plan_evals=p.evaluations)
        return fields

    def _forget_current(self) -> None:
        job, self._job = self._job, None
        if job is not None:
            self._late.append(job)
        self._check_late()

    def wait(self) -> None:
        """Wait until the helper thread has finished every plan given to it (before the models or
        the planners change), and raise if one failed."""
        if self._pool is not None:
            self._pool.submit(lambda: None).result()
        self._forget_current()

    def close(self) -> None:
        """Stop the helper thread (if one was started)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        self._forget_current()
