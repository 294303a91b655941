"""Command latency (``ReplicaParams.command_latency``, :class:`eed.sim.latency.CommandLatency`): the
command computed from frame t acts from t + d; before that the commands issued earlier act."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed.sim.env import WalkerEnv
from eed.sim.latency import CommandLatency
from eed.sim.robot import ReplicaParams


def acting_per_substep(n_latency: int, n_period: int, commands) -> np.ndarray:
    """The twin: which command acts at every physics step, by the definition (the latest command
    whose issue step + n_latency has been reached; zeros before any)."""
    steps = n_period * len(commands)
    out = np.zeros((steps, 4))
    for k in range(steps):
        issued = [i for i in range(len(commands)) if i * n_period + n_latency <= k]
        out[k] = commands[issued[-1]] if issued else 0.0
    return out


@given(st.integers(0, 80), st.integers(1, 30), st.integers(1, 6), st.integers(0, 2**32 - 1))
def test_segments_act_each_command_from_its_issue_plus_the_latency(n_latency, n_period, n_commands, seed):
    commands = np.random.default_rng(seed).normal(size=(n_commands, 4))
    q = CommandLatency(n_latency, n_period)
    got = []
    for u in commands:
        segs = q.segments(u)
        assert sum(n for n, _ in segs) == n_period and all(n > 0 for n, _ in segs)
        got.extend(np.array(a) for n, a in segs for _ in range(n))
    np.testing.assert_array_equal(np.array(got), acting_per_substep(n_latency, n_period, commands))


def test_below_a_period_the_previous_command_acts_first():
    q = CommandLatency(15, 25)
    q.segments(np.ones(4))
    segs = q.segments(2 * np.ones(4))
    assert [n for n, _ in segs] == [15, 10]
    np.testing.assert_array_equal(segs[0][1], np.ones(4))
    np.testing.assert_array_equal(segs[1][1], 2 * np.ones(4))
    q.reset()                                         # nothing in flight: zeros act until the first
    segs = q.segments(np.ones(4))
    assert [n for n, _ in segs] == [15, 10] and not segs[0][1].any() and segs[1][1].all()


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), 0.5])
def test_latency_must_be_a_non_negative_multiple_of_the_timestep(bad):
    with pytest.raises(ValueError, match="command_latency"):
        ReplicaParams(command_latency=bad)
    assert ReplicaParams(command_latency=25.0).latency_substeps() == 25


def _walk(env, commands):
    env.reset(seed=0)
    return [env.step(u) for u in commands]


def test_replica_with_latency_acts_late_and_zero_latency_is_unchanged():
    rng = np.random.default_rng(1)
    commands = rng.uniform(-2, 2, size=(6, 4))
    plain = WalkerEnv()
    zero = WalkerEnv(replica=dataclasses.replace(ReplicaParams(), command_latency=0.0))
    for a, b in zip(_walk(plain, commands), _walk(zero, commands)):
        np.testing.assert_array_equal(a.theta_act, b.theta_act)
    # one period late: the first period is driven by the zeros of the reset, then each command one
    # period after it was issued, i.e. the plain replica fed [0, u_0, u_1, ...]
    late = WalkerEnv(replica=ReplicaParams(command_latency=25.0))
    shifted = np.vstack([np.zeros(4), commands[:-1]])
    for a, b in zip(_walk(late, commands), _walk(plain, shifted)):
        np.testing.assert_allclose(a.theta_act, b.theta_act, atol=1e-12)
    # 10 ms: differs from both
    mid = _walk(WalkerEnv(replica=ReplicaParams(command_latency=10.0)), commands)
    assert not np.allclose(mid[-1].theta_act, _walk(plain, commands)[-1].theta_act)
    assert not np.allclose(mid[-1].theta_act, _walk(plain, shifted)[-1].theta_act)
