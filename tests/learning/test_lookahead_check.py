"""The ranking check of the L14 lookahead model against the replica (eed diagnose --lookahead)."""

import numpy as np
import pytest
from scipy.stats import spearmanr

from eed.learning import lookahead_check as lc
from eed.learning.config import LearnConfig
from eed.learning.rundir import RunDir


def test_rank_correlation_is_spearmans():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = rng.normal(size=9), rng.normal(size=9)
        assert lc.rank_correlation(a, b) == pytest.approx(spearmanr(a, b).statistic)
    assert lc.rank_correlation(np.arange(5.0), 2 * np.arange(5.0)) == pytest.approx(1.0)
    assert np.isnan(lc.rank_correlation(np.ones(4), np.arange(4.0)))


def test_summary_counts_regrets_and_wins():
    rows = [{"rank_corr": 1.0, "loss_model_choice": -3.0, "loss_u_star": -2.0, "loss_best": -3.0},
            {"rank_corr": 0.0, "loss_model_choice": -1.0, "loss_u_star": -2.0, "loss_best": -2.5}]
    s = lc.summarise(rows)
    assert s["states"] == 2 and s["rank_corr_median"] == pytest.approx(0.5)
    assert s["regret_model"] == pytest.approx((0.0 + 1.5) / 2)
    assert s["regret_u_star"] == pytest.approx((1.0 + 0.5) / 2)
    assert s["model_better_than_u_star"] == 0.5 and s["model_worse_than_u_star"] == 0.5
    assert lc.summarise([]) == {"states": 0}


def test_check_scores_real_states_and_refuses_other_runs(tmp_path):
    from eed.learning.mbrl import Learner

    cfg = LearnConfig(samples_s=8.0, seed=3, max_trial_s=4.0, ds_lookahead=4, plan_phases="ds")
    rd = RunDir(tmp_path / "look")
    Learner(cfg, rd, progress=False).run_one()
    report = lc.check(rd.path, candidates=5, max_states=3)
    assert report["summary"]["states"] == 3 and report["horizon"] == 4
    for row in report["states"]:
        # the model's choice is one of the simulated kicks: never better than the best of them
        assert row["loss_best"] <= row["loss_model_choice"] + 1e-12
        assert -4.0 - 1e-9 <= row["loss_best"] <= 0.0  # H = 4 step losses, each in [-1, 0]
    assert "rank correlation" in lc.format_check(report)
    plain = RunDir(tmp_path / "plain")
    plain.create(LearnConfig(samples_s=8.0))
    with pytest.raises(ValueError):
        lc.check(plain.path)
