"""How trials start (interpretation L1; the paper does not say): the DS stance, moving at the gait's
nominal DS entry speed times a spread drawn from the trial's seed; and the seeds themselves."""

from __future__ import annotations

import numpy as np

from eed.learning.config import LearnConfig

START_SPEED_SPREAD = 0.15
"""Interpretation L1: each trial starts at the nominal DS entry speed times U(1 - 0.15, 1 + 0.15),
drawn from the trial's seed, so that trials (and evaluation batches on flat ground, where the seed
draws no terrain) differ; chosen here before any ablation result, the same for every variant."""


def nominal_entry_speed(config: LearnConfig) -> float:
    """Interpretation L1: the forward speed at which the DS stance (rear leg at psi^w = +14 deg,
    phi = 14 deg) holds the target energy, ``sqrt(2 (E* - m g L_stan cos 14 deg) / m)``."""
    from eed import energy
    from eed.params import GaitParams, RobotParams

    r, g = RobotParams(), GaitParams().with_speed(config.speed_at(0.0))
    E_g_stance = float(energy.gravitational_energy(energy.stance_length(r, g) * np.cos(0.5 * g.theta_stride),
                                                   r.m, r.g))
    return float(np.sqrt(max(2.0 * (energy.target_energy(r, g) - E_g_stance) / r.m, 0.0)))


def reset_kwargs(config: LearnConfig, seed: int) -> dict:
    """Start condition of a trial: its initial forward speed (interpretation L1)."""
    if config.initial_speed is not None:
        return {"initial_speed": config.initial_speed}
    rng = np.random.default_rng(seed)
    spread = rng.uniform(1.0 - START_SPEED_SPREAD, 1.0 + START_SPEED_SPREAD)
    return {"initial_speed": nominal_entry_speed(config) * spread}


def trial_seed(config: LearnConfig, trial: int) -> int:
    """Seed of trial ``trial`` (terrain and exploration): a pure function of the run seed."""
    return int(np.random.SeedSequence([config.seed, trial]).generate_state(1)[0])
