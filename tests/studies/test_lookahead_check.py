"""The ranking check of the L14 lookahead model against the replica (eed diagnose --lookahead)."""

import numpy as np
import pytest
from scipy.stats import spearmanr

from eed.studies import lookahead_check as lc
from eed.options import controls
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
    assert "regret_upper_edge" not in s   # rows without the kicks' losses
    # with every kick's loss: the fixed edge rules and where the choices lie
    rows[0].update(loss_kicks=[-2.0, -3.0, -1.0], index_model=1, index_best=1)
    rows[1].update(loss_kicks=[-2.5, -1.5, -1.0], index_model=2, index_best=0)
    s = lc.summarise(rows)
    assert s["regret_upper_edge"] == pytest.approx((2.0 + 1.5) / 2)
    assert s["regret_lower_edge"] == pytest.approx((1.0 + 0.0) / 2)
    assert s["index_model_counts"] == [0, 1, 1] and s["index_best_counts"] == [1, 1, 0]
    # smooth trends: row 1's line falls to the left (picks kick 0, the best); row 0's line is
    # flat-ish rising (slope +0.5) so it picks kick 0 (regret 1.0); its parabola (exact through 3
    # points) picks the best kick
    assert s["regret_smooth"][1] == pytest.approx((1.0 + 0.0) / 2)
    assert s["regret_smooth"][2] == pytest.approx(0.0)


def test_smooth_choice_regret_against_a_direct_fit():
    rng = np.random.default_rng(1)
    kicks = rng.normal(size=(30, 9))
    for deg in (1, 2, 3):
        direct = []
        for row in kicks:
            fit = np.polyval(np.polyfit(np.linspace(-1, 1, 9), row, deg), np.linspace(-1, 1, 9))
            direct.append(row[np.argmin(fit)] - row.min())
        assert lc.smooth_choice_regret(kicks, deg) == pytest.approx(np.mean(direct))
    assert lc.smooth_choice_regret(kicks, 8) == pytest.approx(0.0)   # interpolates every kick


def test_check_scores_real_states_and_refuses_other_runs(tmp_path):
    from eed.learning.mbrl import Learner

    cfg = LearnConfig(samples_s=8.0, seed=3, max_trial_s=4.0, ds_lookahead=4, plan_phases="ds")
    rd = RunDir(tmp_path / "look")
    Learner(cfg, rd, progress=False, controls=controls(cfg)).run_one()
    report = lc.check(rd.path, candidates=5, max_states=3)
    assert report["summary"]["states"] == 3 and report["horizon"] == 4
    for row in report["states"]:
        # the model's choice is one of the simulated kicks: never better than the best of them
        assert row["loss_best"] <= row["loss_model_choice"] + 1e-12
        assert -4.0 - 1e-9 <= row["loss_best"] <= 0.0  # H = 4 step losses, each in [-1, 0]
        assert len(row["loss_kicks"]) == 5 and row["loss_best"] == min(row["loss_kicks"])
        assert row["loss_kicks"][row["index_model"]] == row["loss_model_choice"]
        # what a ceiling analysis needs (eed.studies.kick_ceiling): the state, box and full sim state
        lo, hi = row["box"]
        assert lo <= row["kick_model"] <= hi and lo <= row["u_star"] <= hi
        assert len(row["x"]) == 9 and all(np.isfinite(row["x"]))
        assert len(row["qpos"]) == len(row["qvel"]) > 3 and len(row["frame"]) > 9   # planar: no free joint
    s = report["summary"]
    assert s["regret_upper_edge"] >= 0.0 and s["regret_lower_edge"] >= 0.0
    assert sum(s["index_model_counts"]) == sum(s["index_best_counts"]) == 3
    assert "rank correlation" in lc.format_check(report)
    # the learning trial's DS kicks were drawn (no model yet): not planned, so none is counted; a run
    # whose logs carry planned kicks is counted bin by bin against the box rebuilt from its frames
    assert report["data_kicks"] == {"planned_kicks": 0, "bins": list(lc.POSITION_EDGES), "counts": [0, 0, 0, 0]}
    plain = RunDir(tmp_path / "plain")
    plain.create(LearnConfig(samples_s=8.0))
    with pytest.raises(ValueError):
        lc.check(plain.path)


def test_logged_kick_positions_rebuild_the_box_the_kick_was_chosen_in(tmp_path):
    """A second trial's planned DS kicks (the L14 choice, no dither) lie in the box rebuilt from the
    logged frames: the reconstruction is the box the agent used; the counts add up to those kicks."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.mbrl import Learner

    cfg = LearnConfig(samples_s=8.0, seed=3, max_trial_s=4.0, ds_lookahead=4, plan_phases="ds")
    rd = RunDir(tmp_path / "look")
    learner = Learner(cfg, rd, progress=False, controls=controls(cfg))
    learner.run_one()
    learner.run_one()
    agent = WalkingAgent(cfg, controls=controls(cfg))
    rel = lc.relative_kicks(rd, agent)
    assert rel.size > 0
    assert np.all(rel >= -1e-6) and np.all(rel <= 1.0 + 1e-6)
    pos = lc.logged_kick_positions(rd, agent)
    assert pos["planned_kicks"] == rel.size == sum(pos["counts"])
