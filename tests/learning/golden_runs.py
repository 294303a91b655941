"""Seeded short learning runs whose every step is kept: the behaviour the paper path must not change.

Each run is a few seconds of samples (the first trial explores, the next ones plan with the fitted
models) and the closing evaluation trial. Per step it keeps the trial, phase, support leg, the state
x_t, the control u_t, its source (plan / u* / explore) and the four actuator commands.

``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 bash scripts/portable.sh python -m tests.learning.golden_runs
OUT_DIR [NAME ...]`` writes ``NAME.npz`` per run and the machine's ``FINGERPRINT``;
``tests/learning/test_golden.py`` compares fresh runs with the committed ones, bit for bit, in a
process with the floating point of ``scripts/portable.sh`` (``eed.reproduce.portable``).

The runs are the paper default and every option set that a published result uses (the figures of
``papers/kuo2023_eed/figures`` and the README's status).
"""

from __future__ import annotations

import hashlib
import sys
import tempfile
from pathlib import Path

import numpy as np

SHORT = {"samples_s": 6.0, "max_trial_s": 2.0, "seed": 3}
"""Every golden run: 6 s of samples in trials of at most 2 s, seed 3."""

RUNS: dict[str, dict] = {
    "paper": {},
    "nopmpc": {"control_space": "none"},
    "standard-pmpc": {"control_space": "full"},
    "tde2": {"state": "tde2"},
    "standard": {"state": "standard"},
    "rough15": {"terrain": "rough15"},
    "v0.7": {"speed": "0.7"},
    "tde2ss": {"state": "tde2", "plan_phases": "ss"},
    "dither": {"explore_noise": 0.5},
    "look": {"ds_lookahead": 16, "plan_phases": "ds"},
    "lookdither": {"ds_lookahead": 16, "plan_phases": "ds", "explore_noise": 0.5},
    "lookfull": {"ds_lookahead": 16, "plan_phases": "ds", "explore_noise": 0.5, "control_space": "full"},
    "softkick": {"control_space": "none", "ustar_kick_offset": 1.0},
    "softkick2": {"control_space": "none", "ustar_kick_offset": 2.0},
}
"""Name -> LearnConfig fields beside ``SHORT``."""

KEYS = ("trial", "phase", "support", "x", "u", "source", "command")
"""What is kept of every step record."""


def record(name: str, overrides: dict | None = None) -> dict[str, np.ndarray]:
    """Run ``RUNS[name]`` (or ``overrides``) from scratch and return its steps as arrays."""
    from eed.learning.config import LearnConfig
    from eed.learning.mbrl import Learner
    from eed.learning.rundir import RunDir
    from eed.options import controls

    fields = {**SHORT, **(RUNS[name] if overrides is None else overrides)}
    config = LearnConfig(**fields)
    steps: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        learner = Learner(config, RunDir(Path(tmp) / name), progress=False, controls=controls(config),
                          on_step=lambda rec: steps.append({k: rec[k] for k in KEYS}))
        learner.run()
    return {k: np.array([s[k] for s in steps]) for k in KEYS}


def numerics_fingerprint() -> str:
    """A digest of the floating-point operations a run depends on (NumPy's sin / cos / exp on the
    random Fourier features, a fitted LGM-FF model, one numba pMPC plan) on fixed inputs: two machines
    with the same fingerprint compute the golden runs alike; a different one cannot repeat them bit for
    bit, and the comparison says so instead of failing on the CPU."""
    from eed.model.transition import TransitionModel
    from eed.planner.losses import SaturatingLoss
    from eed.planner.pmpc import PMPC, PMPCOptions

    rng = np.random.default_rng(0)
    X, U = rng.normal(size=(60, 4)), rng.normal(size=(60, 1))
    Xn = X + 0.1 * np.sin(X) + 0.05 * U
    model = TransitionModel(n_frequencies=20, seed=0).fit(X, U, Xn)
    mu, S = model.step(X[0], np.zeros((4, 4)), U[0])
    loss = SaturatingLoss(np.ones(2), np.eye(4)[:2], np.zeros((3, 2)))
    plan = PMPC(model, PMPCOptions(H=3)).prepare().plan(mu, S, loss, -np.ones((3, 1)), np.ones((3, 1)))
    h = hashlib.sha256()
    for a in (np.exp(np.linspace(-3, 3, 101)), np.sin(np.linspace(0, 30, 257)), mu, S, plan.u, plan.means):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()[:16]


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__)
        return 2
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    for name in argv[1:] or list(RUNS):
        np.savez_compressed(out / f"{name}.npz", **record(name))
        print(name, flush=True)
    (out / "FINGERPRINT").write_text(numerics_fingerprint() + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
