"""The env's frames feed the state formulations; the one clamp is the only path to the actuators;
``eed bench sim`` prints its JSON (issue 3, items 3 and 6)."""

import argparse
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from eed.actuation import clamp_actuator_velocities
from eed.bench import sim as bench_sim
from eed.observation import LEFT
from eed.params import RobotParams
from eed.sim.env import WalkerEnv
from eed.states import build_state

R = RobotParams()
ENV = WalkerEnv()
ENV.reset(0)


@pytest.mark.parametrize("name, dim", [("eed", 9), ("tde2", 13), ("standard", 16)])
def test_frames_build_every_state_formulation(name, dim):
    f = ENV.reset(0)
    x = build_state(name, f, LEFT).to_vector()
    assert x.shape == (dim,) and np.all(np.isfinite(x))


@settings(max_examples=30)
@given(st.lists(st.floats(-20.0, 20.0), min_size=4, max_size=4))
def test_every_command_reaches_the_servos_through_the_one_clamp(u):
    theta = ENV.frame.theta.copy()
    ENV.step(u)
    expected = clamp_actuator_velocities(u, theta, R)
    assert np.array_equal(ENV.data.ctrl, expected)
    assert np.all(np.abs(ENV.data.ctrl) <= R.u_max)
    if ENV.termination() is not None or ENV.frame.t > 1.0:
        ENV.reset(0)


def test_bench_sim_prints_json(capsys):
    parser = argparse.ArgumentParser()
    bench_sim.add_arguments(parser)
    assert bench_sim.run(parser.parse_args(["--steps", "20", "--repeats", "1", "--json"])) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["benchmark"] == "sim"
    rows = {(r["terrain"], r["variant"]) for r in out["results"]}
    assert ("flat", "squat") in rows and ("rough_10mm", "stand") in rows and ("rough_15mm", "squat") in rows
    for r in out["results"]:
        assert r["control_steps_per_s"] > 0 and r["real_time_factor"] == pytest.approx(
            r["control_steps_per_s"] * R.dt, rel=0.01)
