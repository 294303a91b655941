"""A short learning run for the options' tests: learn until a model is fitted, then reload it."""

from __future__ import annotations


def learn_until(cfg, path, key: str):
    """Learn ``cfg`` in run directory ``path`` until the agent has model ``key`` (or the budget is
    spent); return ``(models reloaded from the run, the control source)``."""
    from eed.learning.mbrl import Learner, load_models
    from eed.learning.rundir import RunDir
    from eed.options import controls

    rd = RunDir(path)
    source = controls(cfg)
    learner = Learner(cfg, rd, progress=False, controls=source)
    while learner.agent.models.get(key) is None and learner.samples_s < cfg.samples_s:
        learner.run_one()
    return load_models(rd, source), source
