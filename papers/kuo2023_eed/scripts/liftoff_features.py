"""Does the learned frame at t + d (option L26) tell the lift-off better? L24's switch classifier
fitted on the trial logs of some runs and scored on others' (results.md, "Latency"), with L24's
features alone and with L29's (the leg's state at t + d in each run's own learned frame, fitted on
all of that run's logs, as the agent has it after its last trial)::

    python papers/kuo2023_eed/scripts/liftoff_features.py \
        --train papers/kuo2023_eed/figures/latency/runs/lframe-dsd-d25/seed_{0,1,2} \
        --test papers/kuo2023_eed/figures/latency/runs/lframe-dsd-d25/seed_{10,11,12}
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from eed.gait.phases import DS, SS
from eed.learning.rundir import RunDir
from eed.options.frame import FrameModel, frame_data
from eed.options.switch import SwitchModel, switch_data
from eed.params import RobotParams


def data(runs: list[str], with_frame: bool) -> dict:
    parts = {DS: [], SS: []}
    for path in runs:
        rd = RunDir(path)
        lead = rd.config().command_latency * 1e-3
        model = FrameModel(lead).fit(frame_data(rd, lead, RobotParams().dt, {})) if with_frame else None
        for phase, zy in switch_data(rd, {}, model).items():
            parts[phase].append(zy)
    return {p: (np.vstack([z for z, _ in v]), np.concatenate([y for _, y in v])) for p, v in parts.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train", nargs="+", required=True, help="run directories to fit the classifier on")
    p.add_argument("--test", nargs="+", required=True, help="run directories to score it on")
    a = p.parse_args()
    for with_frame in (False, True):
        model = SwitchModel().fit(data(a.train, with_frame))
        for phase, (Z, y) in data(a.test, with_frame).items():
            guess = np.array([model.switches(phase, z) for z in Z])
            print(json.dumps({"features": "L24 + L29 (learned frame at t + d)" if with_frame else "L24",
                              "phase": phase, "switches": int(y.sum()), "caught": int((guess & y).sum()),
                              "false": int((guess & ~y).sum()), "steps_without": int((~y).sum())}))


if __name__ == "__main__":
    main()
