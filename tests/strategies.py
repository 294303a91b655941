"""Hypothesis strategies over the robot's real ranges (shared by the test modules)."""

import numpy as np
from hypothesis import strategies as st

from eed.params import DEG, GaitParams, RobotParams

R = RobotParams()

# Task-space ranges a walking leg visits, with margin: phi from near the knee stop to past phi_max,
# psi beyond +-0.5 theta_stride.
phi = st.floats(min_value=3.0 * DEG, max_value=60.0 * DEG, allow_nan=False)
psi = st.floats(min_value=-30.0 * DEG, max_value=30.0 * DEG, allow_nan=False)
theta_T = st.floats(min_value=-30.0 * DEG, max_value=30.0 * DEG, allow_nan=False)
rate = st.floats(min_value=-8.0, max_value=8.0, allow_nan=False)
theta1 = st.floats(min_value=R.theta1_min, max_value=R.theta1_max, allow_nan=False)
theta2 = st.floats(min_value=R.theta2_min, max_value=R.theta2_max, allow_nan=False)
spring = st.floats(min_value=-0.3, max_value=0.3, allow_nan=False)
v_p = st.floats(min_value=0.0, max_value=1.5, allow_nan=False)


def joint_vectors():
    """(theta_act, theta_spr) 4-vectors whose sums stay inside the hardware joint ranges."""
    def build(t1l, t2l, t1r, t2r, s):
        theta = np.array([t1l, t2l, t1r, t2r])
        spr = np.array(s)
        return theta - spr, spr
    return st.builds(build, theta1, theta2, theta1, theta2, st.lists(spring, min_size=4, max_size=4))
