"""The one clamp (eed/actuation.py): no command beyond +-6 rad/s, never driving a joint further
beyond its hardware limit, NaN/inf rejected. Hypothesis over any float commands and joint angles."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed.actuation import CommandError, clamp_actuator_velocities, joint_limits, within_joint_limits
from eed.params import DEG, RobotParams

R = RobotParams()
LO, HI = joint_limits(R)
any_cmd = st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=4, max_size=4)
any_angle = st.lists(st.floats(-np.pi, np.pi, allow_nan=False), min_size=4, max_size=4)


@given(any_cmd, any_angle)
def test_clamped_command_is_within_limits(u, theta):
    out = clamp_actuator_velocities(u, theta, R)
    assert out.shape == (4,) and np.all(np.abs(out) <= R.u_max)
    theta = np.array(theta)
    assert not np.any((theta <= LO) & (out < 0)) and not np.any((theta >= HI) & (out > 0))


@given(st.lists(st.floats(-R.u_max, R.u_max), min_size=4, max_size=4))
def test_inside_limits_commands_pass_unchanged(u):
    theta = 0.5 * (LO + HI)
    np.testing.assert_array_equal(clamp_actuator_velocities(u, theta, R), np.array(u))


def test_examples_and_errors():
    theta = np.array([36.0, 0.0, 90.0, 84.0]) * DEG  # theta1 L below its limit, theta2 R above
    out = clamp_actuator_velocities([-10.0, 10.0, -3.0, 2.0], theta, R)
    np.testing.assert_array_equal(out, [0.0, 6.0, -3.0, 0.0])
    assert not within_joint_limits(theta, R) and within_joint_limits(0.5 * (LO + HI), R)
    for bad in ([np.nan, 0, 0, 0], [np.inf, 0, 0, 0]):
        with pytest.raises(CommandError):
            clamp_actuator_velocities(bad, np.zeros(4), R)
    with pytest.raises(CommandError):
        clamp_actuator_velocities([0, 0, 0], np.zeros(4), R)
