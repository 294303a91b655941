"""Sec. IV-C4: the state-aware box has half-width delta_hw = 0.6 rad/s on a robot and delta_sim =
1.2 rad/s in the simulation, in learning and in the evaluation trials that end a run."""

import numpy as np
import pytest

from eed.learning.config import LearnConfig
from eed.learning.mbrl import evaluate_models, make_env
from eed.params import PlannerParams


class MarkedHardware:
    """The replica, marked as a robot (``is_hardware``): what ``eed learn --robot`` hands the loop."""

    is_hardware = True

    def __init__(self, env):
        self._env = env

    def __getattr__(self, name):
        return getattr(self._env, name)


@pytest.mark.parametrize("hardware", [False, True])
def test_evaluation_trials_use_the_box_half_width_of_where_they_run(hardware):
    cfg = LearnConfig(max_trial_s=1.5, seed=1)
    env = make_env(cfg)
    env = MarkedHardware(env) if hardware else env
    records = []
    evaluate_models(cfg, {}, env, n=1, on_step=records.append)
    half = np.array([0.5 * (r["box_hi"][0] - r["box_lo"][0]) for r in records])
    expected = PlannerParams().delta_hw if hardware else PlannerParams().delta_sim
    assert len(records) > 20 and all(r["evaluation"] for r in records)
    assert np.all(half <= expected + 1e-9)             # never wider than this place's delta
    assert np.max(half) == pytest.approx(expected)     # and exactly delta where the box is not cut
