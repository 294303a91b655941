"""Options beyond the paper, as control sources that wrap the paper's (:mod:`eed.learning.controls`).

Each option is one small module and one row of ``papers/kuo2023_eed/deviations.md`` (why it exists,
what it measured). :func:`controls` builds the control source of a config, in this one place:

| row | option | module | config field |
|---|---|---|---|
| L8 | plan in one phase only, u* in the other | :mod:`eed.options.phases` | ``plan_phases`` |
| L11 | dither the learning trials' planned controls | :mod:`eed.options.dither` | ``explore_noise`` |
| L14 | the DS kick from a learned model of the loss over H_L steps | :mod:`eed.options.lookahead` | ``ds_lookahead`` |
| L16 | "No pMPC" with a fixed kick offset u* + c delta (ablation) | :mod:`eed.options.kick_offset` | ``ustar_kick_offset`` |
| L19 | u*, holds and box from the frame extrapolated by the latency | :mod:`eed.learning.timing` (the agent's frame) | ``predict`` |
| L20 | the first trial explores near u* | :mod:`eed.options.first_trial` | ``explore_width`` |
| L21 | the command in flight as a model input | :mod:`eed.learning.agent` (the agent's samples) | ``transitions`` |
| L22 | samples from when the servo answers (latency + servo lag) | :mod:`eed.learning.agent` (the agent's samples) | ``servo_lag`` |
| L23 | the phase switch predicted to when the command acts, at constant rates | :mod:`eed.learning.timing` (the agent's phase) | ``predict_switch = "constant-rate"`` |
| L24 | the next frame's phase from a learned classifier of the switches | :mod:`eed.options.switch` | ``predict_switch = "learned"`` |
| L25 | lift-off predicted from the second DS step on, L23's touchdown (nothing learned) | :mod:`eed.learning.agent` (the agent's phase) | ``predict_switch = "ds-duration"`` |
| L26 | the frame at t + d from a learned model of the frame's dynamics | :mod:`eed.options.frame` | ``predict = "learned"`` |
| L27 | the frame at t + d at constant acceleration (nothing learned; L26's control) | :mod:`eed.learning.timing` (the agent's frame) | ``predict = "constant-acceleration"`` |
| L28 | the phase read in the learned frame model's predicted foot forces at t + d | :mod:`eed.options.frame` | ``predict_switch = "frame"`` |
| L29 | L24's classifier also given the leg's state at t + d in the learned frame (L26) | :mod:`eed.options.switch` | ``predict_switch = "learned-frame"`` |
| L30 | L24's lift-off at P > 0.15 (a late lift-off costs more than an early one), L23's touchdown in the agent's frame at t + d | :mod:`eed.options.switch` | ``predict_switch = "learned-liftoff"`` |
| L31 | the learning trials as L24, the evaluations as L30 | :mod:`eed.options.switch` | ``predict_switch = "learned-liftoff-eval"`` |
| L32 | the pMPC's horizon H instead of 3 | :mod:`eed.learning.agent` (the agent's ``options.H``) | ``horizon`` |

The paper path (``eed/learning``, ``eed/gait``, ``eed/planner``, ``eed/model``) imports none of
these (``tests/test_architecture.py``).
"""

from __future__ import annotations

from eed.learning.config import LearnConfig
from eed.learning.controls import ControlSource, paper_controls


class Wrapper:
    """A control source that changes another (``inner``) and hands on what it does not change."""

    def __init__(self, inner: ControlSource):
        self.inner = inner

    @property
    def model_kinds(self) -> dict:
        return self.inner.model_kinds

    def choose(self, s, ctx):
        return self.inner.choose(s, ctx)

    def plans(self, s) -> bool:
        return self.inner.plans(s)

    def fit_own(self, run, config, cache: dict) -> dict:
        return self.inner.fit_own(run, config, cache)


def controls(config: LearnConfig) -> ControlSource:
    """The control source of ``config``: the paper's, wrapped by the options it turns on."""
    from eed.options.dither import Dither
    from eed.options.first_trial import ExploreNear
    from eed.options.kick_offset import KickOffset
    from eed.options.lookahead import LookaheadKick
    from eed.options.phases import PlannedPhases

    from eed.options.frame import LearnedFrame
    from eed.options.switch import LearnedSwitch

    source = paper_controls(config.control_space)
    if config.predict == "learned":
        source = LearnedFrame(source)
    if config.predict_switch in ("learned", "learned-frame", "learned-liftoff", "learned-liftoff-eval"):
        # fitted after the frame model (L29 reads it)
        source = LearnedSwitch(source, on_frame=config.predict_switch == "learned-frame")
    if config.control_space == "none":  # nothing is planned: only the ablation of u* applies
        return KickOffset(source, config.ustar_kick_offset) if config.ustar_kick_offset else source
    if config.explore_width != 1.0:
        source = ExploreNear(source, config.explore_width)
    if config.ds_lookahead:
        source = LookaheadKick(source, config.ds_lookahead, config.n_frequencies, config.seed)
    if config.explore_noise:
        source = Dither(source, config.explore_noise)
    if config.plan_phases != "both":
        source = PlannedPhases(source, config.planned_phases())
    return source
