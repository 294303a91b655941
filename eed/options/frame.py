"""Option L26: the frame at the moment a command acts, from a learned model of the frame's dynamics
(deviation row L26).

With a command latency d the command computed from frame t acts from t + d. u*, the holds and the
box are computed from a frame: the latest one (the paper), the one extrapolated by d at its
measured rates (L19), or, with ``--predict learned``, the one this module predicts:

    frame(t + d) = extrapolate(frame_t, d) + W_k [frame_t, c_{t-1}, c_{t-2}, c_{t-1} - theta_act_dot, 1]

* the correction of the angles ``theta_act``, ``theta_spr``, ``theta_T`` (9) and of their rates (9)
  over L19's constant-rate frame is linear in the frame as read (20 readings), the two commands
  still acting on the robot (``c_{t-1}`` acts over [t, t + d]; the servo's lag carries ``c_{t-2}``
  in) and the actuators' velocity error ``c_{t-1} - theta_act_dot`` (what the servo accelerates on);
* one ridge regression ``W_k`` per tracked phase and support leg (DS / SS x leg 0 / 1): the springs
  and the torso answer to the ground differently in each;
* its labels are the run's own trial logs: the frame at t + d in hindsight, by cubic Hermite
  interpolation between frames t and t+1 on their angles and rates (at d = one period: frame t+1
  itself);
* fitted after every trial (:class:`LearnedFrame`); until a phase and leg has ``MIN_SAMPLES``
  samples, L19's frame;
* option L28 (``--predict-switch frame``): the same regressions also predict the two foot forces
  at t + d (labels linear between the frames), and each command is computed for the phase the
  switching rule of Sec. IV-C1 reads in them (:meth:`FrameModel.predicted_phase`). The frame u* is
  computed from keeps its measured forces.

Why: at d = 25 ms u* + predictor walks 0/10 and with the replica's own phase at t + d 2/10, but
with the replica's own *frame* and phase at t + d 9/10: what one period of latency takes from u* is
the state at the moment the command acts, and at constant rates the springs' and the torso's angles
are 0.02-0.03 rad off, their rates 1-2.5 rad/s (``papers/kuo2023_eed/scripts/switch_oracle.py
--frame true``). Its hand-made control is L27, the frame at constant acceleration
(:func:`eed.learning.timing.extrapolate_accelerating`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eed.gait.phases import DS, GaitPhase, transition
from eed.learning.timing import extrapolate
from eed.observation import SensorFrame, frame_vector
from eed.options import Wrapper
from eed.params import GaitParams, RobotParams

FRAME = "FRAME"
"""Key of the frame model in the agent's models (saved as ``frame.npz``)."""
ANGLES = np.r_[0:8, 16]
"""Indices in :func:`eed.observation.frame_vector` of theta_act (4), theta_spr (4), theta_T."""
RATES = np.r_[8:16, 17]
"""... and of their rates, in the same order."""
FORCES = np.r_[18:20]
"""... and of the foot forces."""
N_FEATURES = 20 + 4 + 4 + 4 + 1
MIN_SAMPLES = 3 * N_FEATURES
"""Samples of a phase and support leg before its model is fitted."""
RIDGE = 1e-2
"""L2 penalty per sample on the standardised weights (the intercept unpenalised)."""


def features(frame_vec: np.ndarray, c_1: np.ndarray, c_2: np.ndarray) -> np.ndarray:
    """The model's input: the frame as read (its :func:`frame_vector`), the commands sent one and two
    steps ago (zeros before the first: at rest) and the actuators' velocity error, and 1."""
    f = np.asarray(frame_vec, dtype=float)
    c_1, c_2 = np.asarray(c_1, dtype=float), np.asarray(c_2, dtype=float)
    return np.r_[f, c_1, c_2, c_1 - f[8:12], 1.0]


def hermite(p0, v0, p1, v1, f: float, T: float):
    """Angles and rates a fraction ``f`` of the way through a period ``T`` on the cubic through
    ``(p0, v0)`` and ``(p1, v1)``."""
    h = (2 * f**3 - 3 * f**2 + 1, f**3 - 2 * f**2 + f, -2 * f**3 + 3 * f**2, f**3 - f**2)
    dh = (6 * f**2 - 6 * f, 3 * f**2 - 4 * f + 1, -6 * f**2 + 6 * f, 3 * f**2 - 2 * f)
    p = h[0] * p0 + h[1] * T * v0 + h[2] * p1 + h[3] * T * v1
    v = (dh[0] * p0 + dh[1] * T * v0 + dh[2] * p1 + dh[3] * T * v1) / T
    return p, v


def target(f0: np.ndarray, f1: np.ndarray, lead: float, T: float) -> np.ndarray:
    """The label: the frame at ``lead`` after frame vector ``f0`` (in hindsight from ``f1``, one
    period ``T`` later) minus L19's constant-rate frame, angles (9) then rates (9), then the change
    of the two foot forces (linear between the frames; option L28 reads the phase in them)."""
    p, v = hermite(f0[ANGLES], f0[RATES], f1[ANGLES], f1[RATES], lead / T, T)
    return np.r_[p - f0[ANGLES] - lead * f0[RATES], v - f0[RATES], (lead / T) * (f1[FORCES] - f0[FORCES])]


def _key(tracked) -> str:
    return f"{'ds' if int(tracked[0]) == 0 else 'ss'}{int(tracked[1])}"


def commands_acting(log_command, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The commands sent one and two steps before step ``k`` of a trial log (zeros before the
    first: at rest), as the agent keeps them (``WalkingAgent._sent``)."""
    zero = np.zeros(4)
    return (np.asarray(log_command[k - 1], dtype=float) if k >= 1 else zero,
            np.asarray(log_command[k - 2], dtype=float) if k >= 2 else zero)


def trial_frame_data(log_frame, log_command, log_tracked, lead: float, T: float) -> dict:
    """Per phase and support leg ``(X, Y)`` from one trial's log: at every step but the last, the
    features of its frame and commands, and the label from the next frame."""
    out: dict[str, tuple[list, list]] = {}
    F, C = np.asarray(log_frame, dtype=float), np.asarray(log_command, dtype=float)
    for k in range(len(F) - 1):
        X, Y = out.setdefault(_key(log_tracked[k]), ([], []))
        X.append(features(F[k], *commands_acting(C, k)))
        Y.append(target(F[k], F[k + 1], lead, T))
    return {k: (np.array(x), np.array(y)) for k, (x, y) in out.items()}


def frame_data(run, lead: float, T: float, cache: dict) -> dict:
    """:func:`trial_frame_data` over every saved trial of ``run`` (cached per trial file)."""
    parts: dict[str, list] = {}
    for path in run.trial_files():
        key = (path.name, "frame", lead)
        if key not in cache:
            with np.load(path, allow_pickle=False) as d:
                ok = {"log_frame", "log_command", "log_tracked"} <= set(d.files) and len(d["log_frame"]) > 1
                cache[key] = (trial_frame_data(d["log_frame"], d["log_command"], d["log_tracked"], lead, T)
                              if ok else None)
        for k, xy in (cache[key] or {}).items():
            parts.setdefault(k, []).append(xy)
    return {k: (np.vstack([x for x, _ in v]), np.vstack([y for _, y in v])) for k, v in parts.items()}


class FrameModel:
    """One ridge regression per tracked phase and support leg of the frame at t + d (module docstring)."""

    def __init__(self, lead: float, params: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None):
        if not lead >= 0.0:
            raise ValueError(f"lead must be >= 0 s, got {lead!r}")
        self.lead = float(lead)
        self.params = dict(params or {})

    def fit(self, data: dict[str, tuple[np.ndarray, np.ndarray]]) -> "FrameModel":
        """``data[key] = (X (n, N_FEATURES), Y (n, 20))``; a key with fewer than MIN_SAMPLES samples
        gets no model (L19's frame there)."""
        for key, (X, Y) in data.items():
            X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
            if len(X) < MIN_SAMPLES:
                continue
            mean, scale = X.mean(axis=0), X.std(axis=0)
            scale = np.where(scale < 1e-6, np.inf, scale)  # a constant reading (a zero force) adds nothing
            mean[-1], scale[-1] = 0.0, 1.0
            Z = (X - mean) / scale
            reg = RIDGE * len(Z) * np.eye(Z.shape[1])
            reg[-1, -1] = 0.0
            A = Z.T @ Z + reg
            # the angles and rates, then the forces (L28): each block as if fitted alone, so that
            # the frame L26 predicts does not depend on whether the forces are learned too
            blocks = [np.ascontiguousarray(Y[:, :18]), np.ascontiguousarray(Y[:, 18:])]
            self.params[key] = (mean, scale, np.hstack([np.linalg.solve(A, Z.T @ b) for b in blocks if b.shape[1]]))
        return self

    def correction(self, tracked: GaitPhase, frame: SensorFrame, c_1, c_2) -> np.ndarray | None:
        """The predicted correction (angles 9, rates 9, foot forces 2) over L19's frame; None
        without a model."""
        key = _key((0 if tracked.phase == DS else 1, tracked.support))
        if key not in self.params:
            return None
        mean, scale, w = self.params[key]
        return ((features(frame_vector(frame), c_1, c_2) - mean) / scale) @ w

    def predict(self, tracked: GaitPhase, frame: SensorFrame, c_1, c_2) -> SensorFrame:
        """The frame at ``lead`` after ``frame`` (tracked in phase ``tracked``; ``c_1``, ``c_2`` the
        commands sent one and two steps before): L19's frame plus the learned correction."""
        guess = extrapolate(frame, self.lead)
        r = self.correction(tracked, frame, c_1, c_2)
        if r is None:
            return guess
        return dataclasses.replace(
            guess, theta_act=guess.theta_act + r[0:4], theta_spr=guess.theta_spr + r[4:8],
            theta_T=float(guess.theta_T + r[8]), theta_act_dot=frame.theta_act_dot + r[9:13],
            theta_spr_dot=frame.theta_spr_dot + r[13:17], theta_T_dot=float(frame.theta_T_dot + r[17]))

    def forces(self, tracked: GaitPhase, frame: SensorFrame, c_1, c_2) -> np.ndarray:
        """The foot forces predicted at ``lead`` after ``frame`` (N, >= 0; option L28); the measured
        ones without a model."""
        F = np.abs(np.asarray(frame.F_foot, dtype=float))
        r = self.correction(tracked, frame, c_1, c_2)
        return F if r is None or r.size < 20 else np.maximum(F + r[18:20], 0.0)

    def predicted_phase(self, tracked: GaitPhase, frame: SensorFrame, c_1, c_2,
                        gait: GaitParams = GaitParams()) -> GaitPhase:
        """Option L28: the phase the switching rule of Sec. IV-C1 reads in the predicted forces."""
        return transition(tracked, self.forces(tracked, frame, c_1, c_2), gait)[0]

    def to_dict(self) -> dict[str, np.ndarray]:
        out = {"lead": np.array(self.lead)}
        for key, (mean, scale, w) in self.params.items():
            out.update({f"{key}_mean": mean, f"{key}_scale": scale, f"{key}_w": w})
        return out

    @classmethod
    def from_dict(cls, arrays) -> "FrameModel":
        keys = [f"{p}{leg}" for p in ("ds", "ss") for leg in (0, 1)]
        return cls(float(arrays["lead"]), {k: (np.asarray(arrays[f"{k}_mean"]), np.asarray(arrays[f"{k}_scale"]),
                                               np.asarray(arrays[f"{k}_w"])) for k in keys if f"{k}_w" in arrays})


class LearnedFrame(Wrapper):
    """Adds the frame model to the inner source's own models; the agent reads it
    (``WalkingAgent.acting_frame``)."""

    @property
    def model_kinds(self) -> dict:
        return {**self.inner.model_kinds, "frame": FrameModel}

    def fit_own(self, run, config, cache: dict) -> dict:
        own = self.inner.fit_own(run, config, cache)
        lead, T = config.command_latency * 1e-3, RobotParams().dt
        model = FrameModel(lead).fit(frame_data(run, lead, T, cache))
        if model.params:
            own[FRAME] = model
        return own
