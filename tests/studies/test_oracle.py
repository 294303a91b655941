"""eed.studies.oracle: the DS planner with the replica as its model leaves the replica as it found
it, chooses inside the state-aware box, and changes nothing outside DS."""

import numpy as np

from eed.gait.phases import DS
from eed.learning.config import LearnConfig
from eed.params import PlannerParams


def test_rollouts_restore_the_replica_and_the_choice_stays_in_the_box():
    from eed.studies import oracle
    from eed.learning.mbrl import make_env
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.studies.sensitivity import snapshot_state

    cfg = LearnConfig(terrain="rough15", seed=1)
    env = make_env(cfg)
    agent = oracle.OracleDSAgent(cfg, env, candidates=5)
    seed = trial_seed(cfg, 10_000)
    frame = env.reset(seed=seed, **reset_kwargs(cfg, seed))
    agent.begin_trial(frame, 10_000)
    ds_steps = 0
    for _ in range(40):
        before = snapshot_state(env)
        command = agent.act(frame)
        after = snapshot_state(env)
        # every candidate's simulation was undone: MuJoCo state, frame, terrain window
        np.testing.assert_array_equal(before[0], after[0])
        assert before[3] == after[3]
        np.testing.assert_array_equal(before[1].theta_act, after[1].theta_act)
        assert np.all(np.abs(command) <= 6.0 + 1e-12)
        if agent.tracker.state.phase == DS:
            ds_steps += 1
            assert abs(agent.chosen_offsets[-1]) <= PlannerParams().delta_sim + 1e-9
        frame = env.step(command)
        agent.observe(frame)
    assert ds_steps > 0 and len(agent.chosen_offsets) == ds_steps
