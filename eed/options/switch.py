"""Option L24: the gait's next phase switch, learned (deviation row L24).

With a command latency d the command computed from frame t acts from t + d. When the gait switches
phase in between, the command was computed for the wrong phase: the kick goes on after the rear foot
has left the ground, or the swing goes on after the foot has landed. The paper's rule (Sec. IV-C1)
sees a switch only in the frame after it.

``--predict-switch learned`` fits, after every trial, one logistic-regression classifier per phase
of "the phase rule will read a switch in the next frame" (the labels: the phase tracker's own
switches, from the trial logs) on features of the frame as read and the one before it:

* DS (lift-off: the rear, kicking foot unloads): ``F_sup``, ``F_sup`` change, the support leg's two
  spring deflections, its length and length rate;
* SS (touchdown): ``F_swg``, ``F_swg`` change, the swing foot's clearance above the support foot
  (:func:`eed.learning.timing.swing_clearance`) and its change, the swing leg's length and rate.

A command is then computed for the next phase when the classifier gives the switch a probability
above one half (:meth:`SwitchModel.switches`). What it predicts is the next frame's phase: with
d close to one period that is the phase when the command acts (at d = 20 ms the next frame's phase
agrees with the replica's phase at t + d in 95 % of DS steps,
``papers/kuo2023_eed/scripts/switch_oracle.py``).

Why: the constant-rate switch rule (L23) catches 24 of 717 lift-offs within 20 ms (the foot force
drops abruptly, not at its rate), and a perfect switch predictor lifts u* + predictor at 20 ms from
0/10 to 5/10. Measured: 13/20 at 20 ms after 480 s of samples; the hand-made control, a fixed DS
duration (L25, nothing learned), walks 13/20 as well (results.md, "Latency: the paper's control
loop").

Option L29 (``--predict-switch learned-frame``, with ``--predict learned``): the same classifiers
given, in addition, the leg's state at t + d in the learned frame (option L26; ``AHEAD_FEATURES``):
the support leg's spring deflections, length and rate in DS; the swing foot's clearance, the swing
leg's length and rate in SS. At one period of latency the lift-off is what u* misses most (with a
learned frame and the replica's own lift-off u* walks 13/20 at 25 ms, with L24's 5/20), and the
springs of the support leg at t + d tell it: with them the classifier catches 91 % of lift-offs
instead of 73 %, with 5 % false ones instead of 14 % (``papers/kuo2023_eed/scripts/liftoff_features.py``;
results.md, "Latency").

Option L30 (``--predict-switch learned-liftoff``): L24's lift-off classifier, read with a threshold
set by what each error costs, and the touchdown by L23's rule read in the agent's frame at t + d
(with ``--predict learned``, option L26's). At one period of latency a lift-off met one period late
makes the kick go on in the air, and u* falls on every start; one met one period early costs little
(with the learned frame, the replica's own phase walks 17/20, its lift-off always one period late
0/20, always one period early 14/20; ``switch_oracle.py --phase true,true-early``). The decision
that minimises the expected cost of the two errors switches when ``P(lift-off) > c_early / (c_early
+ c_late)``: with the costs counted as those walks lost (3 and 17 of 17), ``LIFTOFF_THRESHOLD`` =
3 / 20 = 0.15 (L24 switches at one half).

Option L31 (``--predict-switch learned-liftoff-eval``): the learning trials as L24, the evaluations
as L30. Under L30 the swing often goes out before the rear foot unloads, and a swing unloads it: the
classifier, fitted on those trials, learns lift-offs the agent itself made, not the ones the kick
makes (in the last trials of L30's runs 37 % of the DS phases got no kick at all, against 16 %
under L24), and its evaluations walk 8/20. L24's classifiers, fitted on trials that kick until a
lift-off is likely, walk 70-95 % of 20 starts each when read as L30 (results.md, "Latency"). So the
learning trials read the lift-off at one half (their data show the kick's own lift-off), and the
walks that count, at the cost-minimising threshold.
"""

from __future__ import annotations

import numpy as np

from eed.gait.phases import DS, SS, GaitPhase, transition
from eed.learning.timing import swing_clearance
from eed.options.frame import commands_acting
from eed.observation import SensorFrame, frame_from_vector
from eed.options import Wrapper
from eed.params import GaitParams, RobotParams
from eed.states import measure_leg

SWITCH = "SWITCH"
"""Key of the switch model in the agent's models (saved as ``switch.npz``)."""
FEATURES = {DS: ("F_sup", "dF_sup", "theta_spr_1_sup", "theta_spr_2_sup", "L_sup", "L_dot_sup"),
            SS: ("F_swg", "dF_swg", "clearance", "d_clearance", "L_swg", "L_dot_swg")}
"""The classifier's inputs per phase (the module docstring)."""
MIN_EVENTS = 5
"""Switches (and as many non-switches) needed in a phase's data before its classifier is fitted."""
RIDGE = 1e-2
"""L2 penalty on the standardised weights (keeps the fit finite when the classes separate)."""


LIFTOFF_THRESHOLD = 3.0 / (3.0 + 17.0)
"""Option L30: P(lift-off) above which a command is computed for SS, c_early / (c_early + c_late)
with the costs of a lift-off met one period early and late counted as the walks each loses at 25 ms
(3 and 17 of 17; the module docstring)."""


AHEAD_FEATURES = {DS: ("theta_spr_1_sup_ahead", "theta_spr_2_sup_ahead", "L_sup_ahead", "L_dot_sup_ahead"),
                  SS: ("clearance_ahead", "L_swg_ahead", "L_dot_swg_ahead")}
"""Option L29: the classifier's further inputs, read in the learned frame at t + d (L26)."""


def features(state: GaitPhase, frame: SensorFrame, previous: SensorFrame | None,
             robot: RobotParams = RobotParams(), ahead: SensorFrame | None = None) -> np.ndarray:
    """``FEATURES[state.phase]`` of ``frame`` (changes against ``previous``; 0 without one), and with
    ``ahead`` (the learned frame at t + d, option L29) ``AHEAD_FEATURES[state.phase]`` read in it."""
    base = _features(state, frame, previous, robot)
    if ahead is None:
        return base
    if state.phase == DS:
        leg = measure_leg(ahead, state.support, robot)
        return np.r_[base, leg.theta_spr[0], leg.theta_spr[1], leg.L, leg.L_dot]
    leg = measure_leg(ahead, state.swing, robot)
    return np.r_[base, swing_clearance(ahead, state.support, robot), leg.L, leg.L_dot]


def _features(state: GaitPhase, frame: SensorFrame, previous: SensorFrame | None,
              robot: RobotParams = RobotParams()) -> np.ndarray:
    F = np.abs(np.asarray(frame.F_foot, dtype=float))
    F_prev = F if previous is None else np.abs(np.asarray(previous.F_foot, dtype=float))
    if state.phase == DS:
        leg = measure_leg(frame, state.support, robot)
        i = state.support
        return np.array([F[i], F[i] - F_prev[i], leg.theta_spr[0], leg.theta_spr[1], leg.L, leg.L_dot])
    i = state.swing
    leg = measure_leg(frame, i, robot)
    h = swing_clearance(frame, state.support, robot)
    h_prev = h if previous is None else swing_clearance(previous, state.support, robot)
    return np.array([F[i], F[i] - F_prev[i], h, h - h_prev, leg.L, leg.L_dot])


def _fit_logistic(Z: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ridge logistic regression by Newton's method on standardised ``Z``: ``(mean, scale, w)``
    with ``p = sigmoid([ (z - mean) / scale, 1 ] @ w)``."""
    mean, scale = Z.mean(axis=0), Z.std(axis=0) + 1e-9
    A = np.c_[(Z - mean) / scale, np.ones(len(Z))]
    w = np.zeros(A.shape[1])
    reg = RIDGE * np.eye(len(w))
    reg[-1, -1] = 0.0
    for _ in range(50):
        p = 1.0 / (1.0 + np.exp(-np.clip(A @ w, -50, 50)))
        step = np.linalg.solve((A * (p * (1 - p))[:, None]).T @ A + reg + 1e-9 * np.eye(len(w)),
                               A.T @ (p - y) + reg @ w)
        w -= step
        if np.max(np.abs(step)) < 1e-8:
            break
    return mean, scale, w


class SwitchModel:
    """One logistic classifier per phase of "the next frame reads a phase switch". A switch is
    predicted above one half, a lift-off above the ``liftoff_threshold`` its reader asks for
    (option L30: ``LIFTOFF_THRESHOLD``)."""

    LIFTOFF_THRESHOLD = LIFTOFF_THRESHOLD
    """Option L30's threshold, for the agent (which reads the model, not this module)."""

    def __init__(self, params: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None):
        self.params = dict(params or {})

    def fit(self, data: dict[str, tuple[np.ndarray, np.ndarray]]) -> "SwitchModel":
        """``data[phase] = (Z (n, 6), switched (n,))``; a phase with fewer than MIN_EVENTS of either
        class gets no classifier (its phase is then taken as measured)."""
        for phase, (Z, y) in data.items():
            y = np.asarray(y, dtype=float)
            if min(y.sum(), len(y) - y.sum()) >= MIN_EVENTS:
                self.params[phase] = _fit_logistic(np.asarray(Z, dtype=float), y)
        return self

    def probability(self, phase: str, z) -> float:
        """P(the next frame reads a switch | features z); NaN without a classifier for ``phase``."""
        if phase not in self.params:
            return float("nan")
        mean, scale, w = self.params[phase]
        a = float(np.r_[(np.asarray(z, dtype=float) - mean) / scale, 1.0] @ w)
        return float(1.0 / (1.0 + np.exp(-np.clip(a, -50, 50))))

    def switches(self, phase: str, z, liftoff_threshold: float = 0.5) -> bool:
        """Whether a switch is predicted: P above one half, in DS above ``liftoff_threshold``."""
        if not 0.0 < liftoff_threshold < 1.0:
            raise ValueError(f"liftoff_threshold must lie in (0, 1), got {liftoff_threshold!r}")
        return self.probability(phase, z) > (liftoff_threshold if phase == DS else 0.5)

    def predicted_phase(self, state: GaitPhase, frame: SensorFrame, previous: SensorFrame | None,
                        robot: RobotParams = RobotParams(), gait: GaitParams = GaitParams(),
                        ahead: SensorFrame | None = None, liftoff_threshold: float = 0.5) -> GaitPhase:
        """The phase the next frame will read: the switch of Sec. IV-C1's rule when the classifier
        says so (roles as the rule swaps them), else ``state``. ``ahead``: the learned frame at
        t + d, for a classifier fitted with it (option L29); ``liftoff_threshold``: option L30."""
        if not self.switches(state.phase, features(state, frame, previous, robot, ahead), liftoff_threshold):
            return state
        F = np.abs(np.asarray(frame.F_foot, dtype=float)).copy()
        if state.phase == DS:
            F[state.support] = 0.0
        else:
            F[state.swing] = max(F[state.swing], gait.F_touchdown)
        return transition(state, F, gait)[0]

    def to_dict(self) -> dict[str, np.ndarray]:
        out = {}
        for phase, (mean, scale, w) in self.params.items():
            out.update({f"{phase}_mean": mean, f"{phase}_scale": scale, f"{phase}_w": w})
        return out

    @classmethod
    def from_dict(cls, arrays) -> "SwitchModel":
        return cls({p: (np.asarray(arrays[f"{p}_mean"]), np.asarray(arrays[f"{p}_scale"]), np.asarray(arrays[f"{p}_w"]))
                    for p in (DS, SS) if f"{p}_w" in arrays})


def trial_switch_data(log_frame, log_tracked, log_t, robot: RobotParams = RobotParams(),
                      frame_model=None, log_command=None) -> dict:
    """Per phase ``(Z, switched)`` from one trial's log: at every step but the last, the features of
    its frame (and the one before) in the tracked phase, and whether the tracker's phase at the next
    step differs (a switch read in the next frame). With a ``frame_model`` (option L29) also the
    features of its frame at t + d, predicted from the logged commands as the agent does."""
    out = {DS: ([], []), SS: ([], [])}
    frames = [frame_from_vector(v, t) for v, t in zip(log_frame, log_t)]
    for k in range(len(frames) - 1):
        state = GaitPhase(DS if log_tracked[k][0] == 0 else SS, int(log_tracked[k][1]))
        nxt = (int(log_tracked[k + 1][0]), int(log_tracked[k + 1][1]))
        ahead = None if frame_model is None else frame_model.predict(state, frames[k], *commands_acting(log_command, k))
        out[state.phase][0].append(features(state, frames[k], frames[k - 1] if k else None, robot, ahead))
        out[state.phase][1].append(nxt != (int(log_tracked[k][0]), int(log_tracked[k][1])))
    return {p: (np.array(z).reshape(-1, _width(p, frame_model)), np.array(y, dtype=bool)) for p, (z, y) in out.items()}


def _width(phase: str, frame_model) -> int:
    """The classifier's number of inputs in ``phase`` (L29's ahead features with a frame model)."""
    return len(FEATURES[phase]) + (len(AHEAD_FEATURES[phase]) if frame_model is not None else 0)


def switch_data(run, cache: dict, frame_model=None) -> dict:
    """:func:`trial_switch_data` over every saved trial of ``run`` (cached per trial file; with a
    ``frame_model``, which changes with every fit, not cached)."""
    def load(path):
        with np.load(path, allow_pickle=False) as d:
            if "log_tracked" not in d.files or len(d["log_t"]) < 2:
                return None
            if frame_model is None:
                return trial_switch_data(d["log_frame"], d["log_tracked"], d["log_t"])
            if "log_command" not in d.files:
                return None
            return trial_switch_data(d["log_frame"], d["log_tracked"], d["log_t"], frame_model=frame_model,
                                     log_command=d["log_command"])

    parts = {DS: [], SS: []}
    for path in run.trial_files():
        if frame_model is not None:
            data = load(path)
        else:
            key = (path.name, "switch")
            if key not in cache:
                cache[key] = load(path)
            data = cache[key]
        if data is not None:
            for p in parts:
                parts[p].append(data[p])
    return {p: (np.vstack([z for z, _ in v]) if v else np.zeros((0, _width(p, frame_model))),
                np.concatenate([y for _, y in v]) if v else np.zeros(0, bool)) for p, v in parts.items()}


class LearnedSwitch(Wrapper):
    """Adds the switch model to the inner source's own models; the agent reads it
    (``WalkingAgent.acting_phase``). ``on_frame`` (option L29): the classifier also reads the inner
    source's learned frame at t + d (``FRAME``, option L26, fitted first)."""

    def __init__(self, inner, on_frame: bool = False):
        super().__init__(inner)
        self.on_frame = on_frame

    @property
    def model_kinds(self) -> dict:
        return {**self.inner.model_kinds, "switch": SwitchModel}

    def fit_own(self, run, config, cache: dict) -> dict:
        own = self.inner.fit_own(run, config, cache)
        frame_model = own.get("FRAME") if self.on_frame else None
        if self.on_frame and frame_model is None:
            return own  # no frame model yet: the tracker's phase (the agent's fallback)
        model = SwitchModel().fit(switch_data(run, cache, frame_model))
        if model.params:
            own[SWITCH] = model
        return own
