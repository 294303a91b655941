"""eed diagnose --plan-gradient: the replica's H-step rollout leaves the simulation untouched and
answers one step as the one-step probe does; the report's descent share; clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from eed.learning.config import LearnConfig
from eed.studies import plan_gradient as pg
from eed.studies import sensitivity as sn
from tests.studies.test_sensitivity import _walk_to_ss


@pytest.mark.parametrize("latency", [0.0, 15.0])
def test_replica_rollout_restores_the_replica_and_its_first_step_is_the_one_step_probe(latency):
    cfg = LearnConfig(control_space="none", samples_s=1.0, command_latency=latency)
    env, agent, frame, command = _walk_to_ss(cfg)
    gp, u = agent.acted.step.gait_phase, agent.acted.command.u.copy()
    f = agent.window / agent.robot.dt
    U_seq = np.tile(u, (4, 1))
    before = (env.data.qpos.copy(), env.data.qvel.copy(), env.data.time)
    X = pg.replica_rollout(env, agent, gp, U_seq, f)
    np.testing.assert_array_equal(X, pg.replica_rollout(env, agent, gp, U_seq, f))
    for b, a in zip(before, (env.data.qpos, env.data.qvel, env.data.time)):
        np.testing.assert_array_equal(b, a)
    assert X.shape == (4, agent.layout.dim())
    # the answer of the first state to u_1 by the rollout equals the one-step probe's (another code path)
    eps = 0.05
    J = np.zeros((X.shape[1], u.size))
    for j in range(u.size):
        up, dn = U_seq.copy(), U_seq.copy()
        up[0, j] += eps
        dn[0, j] -= eps
        J[:, j] = (pg.replica_rollout(env, agent, gp, up, f)[0] - pg.replica_rollout(env, agent, gp, dn, f)[0]) / (2 * eps)
    J1 = sn.simulator_jacobian(env, agent, env.frame, u, eps, window=f)
    np.testing.assert_allclose(J, J1, rtol=1e-9, atol=1e-12)
    # a command's answer persists: the swing leg is still ahead a step later (a rate servo)
    names = agent.layout.names()
    assert J[names.index("phi_swg"), 0] > 0.002


def test_report_descent_share_and_per_step_rows():
    names = ["phi_swg", "psi_swg", "theta_T", "E_g"]
    tL = np.array([[1.0, 1.0], [1.0, -1.0], [-2.0, 0.5]])
    mL = np.array([[2.0, 0.0], [-1.0, -0.5], [-1.0, 3.0]])  # dot products 2, -0.5, 3.5
    tX = np.ones((3, 2, 4, 2))
    mX = -np.ones((3, 2, 4, 2))
    rep = pg.report({"dL": (tL, mL), "dx": (tX, mX)}, names)
    assert rep["states"] == 3 and rep["H"] == 2
    assert rep["descent"] == pytest.approx(2 / 3)
    assert [r["dim"] for r in rep["dx"][1]] == ["phi_swg"] * 2 + ["psi_swg"] * 2 + ["theta_T"] * 2
    assert all(r["sign_agreement"] == 0.0 for r in rep["dx"][2])
    with pytest.raises(ValueError, match="no SS stretch"):
        pg.report({"dL": (np.zeros((0, 2)), np.zeros((0, 2))), "dx": (np.zeros((0, 2, 4, 2)),) * 2}, names)


def test_options_and_cli_errors(tmp_path, capsys):
    from eed.cli import main
    from eed.learning.rundir import RunDir

    with pytest.raises(ValueError):
        pg.PlanGradientOptions(H=0)
    RunDir(tmp_path / "run").create(LearnConfig(control_space="none"))
    assert main(["diagnose", str(tmp_path / "run"), "--plan-gradient"]) == 2
    assert "no saved SS model" in capsys.readouterr().err
    assert main(["diagnose", str(tmp_path / "run"), "--plan-gradient", "--horizon", "0"]) == 2
    assert "H, steps and every" in capsys.readouterr().err
