"""Shared builders and Hypothesis strategies for the hardware tests."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from eed.observation import SensorFrame
from eed.params import DEG
from hardware.interface import HardwareFrame


def make_frame(theta_act=None, seq=1, stamp=0.0, trial=0, status=0, imu_yaw=0.0, boom_angle=0.0,
               theta_spr=None, t=0.0, cmd_age=float("inf")) -> HardwareFrame:
    theta_act = np.array([62, -20, 90, 8], float) * DEG if theta_act is None else np.asarray(theta_act, float)
    theta_spr = np.zeros(4) if theta_spr is None else np.asarray(theta_spr, float)
    sensor = SensorFrame(t=t, theta_act=theta_act, theta_spr=theta_spr, theta_act_dot=np.arange(4) * 0.1,
                         theta_spr_dot=-np.arange(4) * 0.01, theta_T=0.01, theta_T_dot=-0.02,
                         F_foot=np.array([55.0, 0.5]))
    return HardwareFrame(seq=seq, stamp=stamp, sensor=sensor, imu_yaw=imu_yaw, boom_angle=boom_angle,
                         u_applied=np.array([0.1, -0.2, 0.3, -0.4]), status=status, trial=trial,
                         cmd_seq=seq, cmd_age=cmd_age)


finite = st.floats(-1e6, 1e6, allow_nan=False)
# joint angles from well inside to well beyond the hardware ranges (theta1 [36.5, 143.5] deg,
# theta2 [-40.5, 83.5] deg), with the limit values themselves drawn often
joint_angle = st.one_of(
    st.floats(-200 * DEG, 200 * DEG, allow_nan=False),
    st.sampled_from([36.5 * DEG, 143.5 * DEG, -40.5 * DEG, 83.5 * DEG]),
)
thetas = st.lists(joint_angle, min_size=4, max_size=4).map(np.array)
command_value = st.one_of(
    st.floats(-50, 50, allow_nan=False),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([6.0, -6.0, 6.000001, -6.000001, 0.0]),
)
commands = st.lists(command_value, min_size=4, max_size=4).map(np.array)
