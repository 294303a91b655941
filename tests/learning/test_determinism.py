"""A learning run is deterministic for its seed (issue: learn to walk), however loaded the machine."""

import numpy as np
import pytest

from eed.learning.config import LearnConfig
from eed.learning.mbrl import Learner
from eed.learning.ahead import planner_options
from eed.learning.rundir import RunDir


def test_simulation_plans_have_no_wall_clock_deadline():
    assert planner_options(hardware=False).deadline == float("inf")
    assert planner_options(hardware=True).deadline == 0.015  # HARDWARE_PLAN_DEADLINE


@pytest.mark.smoke
def test_same_seed_gives_the_same_samples(tmp_path):
    cfg = LearnConfig(samples_s=1.0, seed=5, max_trial_s=0.5)
    runs = []
    for name in ("a", "b"):
        learner = Learner(cfg, RunDir(tmp_path / name), progress=False)
        learner.run()
        runs.append(learner.agent.dataset)
    for phase in ("DS", "SS"):
        for a, b in zip(runs[0].buffer(phase).arrays(), runs[1].buffer(phase).arrays()):
            np.testing.assert_array_equal(a, b)
    assert len(runs[0]) == len(runs[1]) >= 40
