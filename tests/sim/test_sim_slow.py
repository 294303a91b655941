"""Longer checks of the replica, excluded from the default suite (``pytest -m slow tests/sim``)."""

import numpy as np
import pytest

from eed.sim.balance import work_energy_balance
from eed.sim.env import WalkerEnv
from eed.sim.robot import ReplicaParams
from eed.sim.terrain import ROUGH_10MM, ROUGH_15MM

pytestmark = pytest.mark.slow


def _random_balances(env, n_trials: int):
    out = []
    for seed in range(n_trials):
        rng = np.random.default_rng(seed)
        env.reset(seed)
        out.append(work_energy_balance(env, rng.uniform(-8.0, 8.0, (40, 4))))
    return out


@pytest.mark.parametrize("terrain", [None, ROUGH_10MM])
def test_balance_closes_over_random_commands(terrain):
    """Violent runs: 1 s of uniform random commands in +-8 rad/s (clamped to 6), 20 resets. The
    actuators put in 35-70 J per second and the dampers and contacts take out as much, so the
    residual scales with that throughput: stated bound 0.01 J/s + 0.2 % of sum |W_i| (measured: up to
    0.14 J, 0.12 %). It is integration error, not a source of energy: see the next test."""
    env = WalkerEnv() if terrain is None else WalkerEnv(terrain=terrain)
    for b in _random_balances(env, 20):
        throughput = sum(abs(w) for w in b.work.values())
        assert abs(b.residual) < 0.01 * b.duration + 0.002 * throughput


def test_balance_residual_converges_with_the_timestep():
    """Halving the physics step halves the residual of violent runs (first order, Euler): measured
    0.046/0.141/0.006/0.016 J at 1 ms, 0.022/0.069/0.002/0.013 J at 0.5 ms."""
    coarse = _random_balances(WalkerEnv(), 6)
    fine = _random_balances(WalkerEnv(replica=ReplicaParams(timestep=0.0005)), 6)
    sc = sum(abs(b.residual) for b in coarse)
    sf = sum(abs(b.residual) for b in fine)
    assert sf < 0.7 * sc


def test_no_static_penetration_on_15mm_terrain_over_many_seeds():
    env = WalkerEnv(terrain=ROUGH_15MM)
    for seed in range(20):
        env.reset(seed)
        for _ in range(20):
            f = env.step(np.zeros(4))
        d = env.data
        assert max([-d.contact[i].dist for i in range(d.ncon)] + [0.0]) < 1e-3
        assert f.F_foot.min() > 20.0
