"""Distance from the IMU z-rotation and the boom (Sec. V-B); frame validation."""

import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from eed.params import describe
from hardware.interface import (BoomParams, HardwareFrame, Robot, YawAccumulator, distance_walked,
                                wrap_angle)
from hardware.safety import SafeRobot
from hardware.udp_robot import UdpRobot, parse_address
from tests.hardware.hw_strategies import make_frame


def test_boom_radius_from_270_degrees_is_8_23_metres():
    boom = BoomParams()
    assert boom.radius == pytest.approx(8.23 / (1.5 * math.pi))
    assert boom.radius == pytest.approx(1.7465, abs=1e-4)
    assert distance_walked(1.5 * math.pi) == pytest.approx(8.23)
    assert all(row["symbol"] and row["unit"] and row["source"] for row in describe(boom))


def test_wrap_angle_range():
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-0.1) == -0.1


@given(st.lists(st.floats(-3.0, 3.0), min_size=1, max_size=300), st.floats(-math.pi, math.pi))
def test_yaw_accumulator_unwraps_an_imu_heading_stream(increments, start):
    """The IMU reports wrap(psi); the accumulator recovers psi - psi_0 while steps are < pi."""
    acc = YawAccumulator()
    true = start
    acc.update(wrap_angle(true))
    for d in increments:
        true += d
        total = acc.update(wrap_angle(true))
    assert total == pytest.approx(true - start, abs=1e-9 * (1 + len(increments)))


def test_three_quarter_turns_of_boom_walk_the_target_distance():
    acc = YawAccumulator()
    for psi in np.linspace(0.0, 1.5 * math.pi, 1000):
        acc.update(wrap_angle(psi))
    assert distance_walked(acc.total) == pytest.approx(8.23, rel=1e-9)
    with pytest.raises(ValueError):
        acc.update(float("nan"))


def test_hardware_frame_validates():
    with pytest.raises(ValueError):
        make_frame(imu_yaw=float("nan"))
    f = make_frame(status=0b101)
    assert f.status_names() == ["watchdog_hold", "joint_limit"]
    with pytest.raises(ValueError):
        HardwareFrame(seq=1, stamp=0.0, sensor=f.sensor, imu_yaw=0.0, boom_angle=0.0, u_applied=np.zeros(3))


def test_implementations_satisfy_the_robot_protocol():
    assert isinstance(UdpRobot(), Robot)
    assert isinstance(SafeRobot(UdpRobot()), Robot)
    assert parse_address("udp://10.0.0.2:9000") == ("10.0.0.2", 9000)
    assert parse_address("127.0.0.1") == ("127.0.0.1", 9740)
    with pytest.raises(ValueError):
        parse_address("host:port")
