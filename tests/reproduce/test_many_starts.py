"""papers/kuo2023_eed/scripts/many_starts.py: a run's final models walked from many starts."""

import json
from pathlib import Path

from eed.learning.config import LearnConfig
from tests.reproduce.paper_scripts import load_script


def _script():
    return load_script("many_starts")


def test_walks_are_those_of_eed_evaluate_and_the_phase_rule_can_be_replaced(tmp_path):
    """Twin: the count of walks from N starts is ``eed evaluate --trials N``'s success rate times N,
    its first start the closing evaluation's start; ``predict_switch`` replaces the run's phase rule
    (u* + predictor at 20 ms: as measured, and with L25's fixed DS duration)."""
    from eed.learning.mbrl import Learner, evaluate_models, load_models, make_env
    from eed.learning.rundir import RunDir
    from eed.options import controls

    cfg = LearnConfig(control_space="none", predict="constant-rate", command_latency=20.0,
                      samples_s=2.0, seed=3, max_trial_s=4.0, target_distance=1.0)
    rd = RunDir(tmp_path / "run")
    Learner(cfg, rd, progress=False, controls=controls(cfg)).run_one()
    many = _script()
    for switch in (None, "ds-duration"):
        row = many.walk_run((str(rd.path), 3, switch))
        run_cfg = cfg if switch is None else LearnConfig(**{**json.loads(cfg.to_json()), "predict_switch": switch})
        source = controls(run_cfg)
        ref = evaluate_models(run_cfg, load_models(rd, source), make_env(run_cfg), n=3, controls=source)
        assert row["predict_switch"] == run_cfg.predict_switch
        assert row["of"] == 3 and row["walks"] == round(ref["success_rate"] * 3)
        assert row["first_walks"] == ref["success"] and row["distances_m"] == ref["distances_m"]
