"""Teaching data from the replica for tutorials 04 and 05 (a helper, not a tutorial: not numbered).

The replica (``eed.sim.env.WalkerEnv``) stands in double support while both knees are pumped with
random velocities ``phi_dot`` in ``[-amplitude, amplitude]`` rad/s, each held for 0.1 s (4 control
steps); the actuators are otherwise pulled back to where they started (10/s proportional loop), so the
robot bounces on its springs without walking away or falling. Each transition records the 9-D energy
state of Eq. (16) with the rear (left) leg as support. This stands in for the MBRL loop's data in the
model tutorials; it is not the paper's dataset.
"""

from __future__ import annotations

import numpy as np

from eed import kinematics, states
from eed.observation import LEFT


def pumping_episode(env, seed: int, n_steps: int, amplitude: float = 0.8):
    """Transitions ``(X, U, X_next)`` ((n, 9), (n, 1), (n, 9)) of one pumping episode of ``env``."""
    frame = env.reset(seed)
    pump = np.random.default_rng(seed)
    theta_act0 = frame.theta_act.copy()
    x = states.build_state("eed", frame, LEFT).to_vector()
    X, U, X_next, u = [], [], [], np.zeros(1)
    for k in range(n_steps):
        if k % 4 == 0:
            u = pump.uniform(-amplitude, amplitude, 1)
        command = 10.0 * (theta_act0 - frame.theta_act)               # pull the actuators back
        for leg in (0, 1):
            command[2 * leg:2 * leg + 2] += kinematics.local_rates_from_task(u[0], 0.0)
        frame = env.step(command)
        x_next = states.build_state("eed", frame, LEFT).to_vector()
        X.append(x), U.append(u.copy()), X_next.append(x_next)
        x = x_next
    return np.array(X), np.array(U), np.array(X_next)


def train_and_test(env, n_episodes: int, n_steps: int):
    """Episodes ``0 .. n_episodes - 2`` concatenated for training, the last one for testing:
    ``((X, U, X_next), (X, U, X_next))``."""
    episodes = [pumping_episode(env, seed, n_steps) for seed in range(n_episodes)]
    train = tuple(np.concatenate(parts) for parts in zip(*episodes[:-1]))
    return train, episodes[-1]
