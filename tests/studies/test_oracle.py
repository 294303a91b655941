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


def test_main_walks_the_same_in_parallel_and_refuses_an_empty_batch(capsys):
    """``--workers 2`` walks the same starts as one process, in the same order; ``--first-seed``
    splits a batch; ``--predict-switch`` reaches the agent's config."""
    import json

    import pytest

    from eed.studies import oracle

    argv = ["--terrain", "flat", "--seeds", "2", "--starts", "1", "--candidates", "2", "--horizon", "1",
            "--target-distance", "0.3", "--latency", "20", "--predict", "constant-rate",
            "--predict-switch", "ds-duration", "--json"]
    outs = []
    for extra in ([], ["--workers", "2"]):
        assert oracle.main(argv + extra) == 0
        outs.append(json.loads(capsys.readouterr().out))
    assert outs[0]["walks"] == outs[1]["walks"] and [w["seed"] for w in outs[0]["walks"]] == [0, 1]
    assert outs[0]["summary"]["predict_switch"] == "ds-duration" and outs[0]["summary"]["seeds"] == [0, 2]
    assert oracle.main(argv + ["--first-seed", "1"]) == 0
    tail = json.loads(capsys.readouterr().out)
    assert tail["walks"] == outs[0]["walks"][1:]
    with pytest.raises(SystemExit):
        oracle.main(argv + ["--first-seed", "2"])
