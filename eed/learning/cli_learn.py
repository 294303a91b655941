"""``eed learn``: learn to walk from scratch (Sec. III-D, Fig. 4) in the MuJoCo replica, optionally
with the live browser view, or on a robot behind the hardware protocol."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import argparse

from eed.learning.config import (CONTROL_SPACES, PLAN_PHASES, PREDICTORS, RETIRED, STATES, SWITCH_PREDICTORS, TERRAINS, TRANSITIONS, LearnConfig,
                                 retired_message)


class StopRequested(Exception):
    """The live view's --max-seconds ran out: stop the run as after Ctrl-C (samples kept)."""


def add_arguments(parser) -> None:
    parser.add_argument("--state", choices=STATES, default="eed",
                        help="state formulation: eed (Eq. 16, ours), tde2 (Eq. 32), standard (Eq. 31)")
    parser.add_argument("--control-space", choices=CONTROL_SPACES, default="state-aware",
                        help="state-aware (Eq. 24-30, ours), full (standard pMPC), none (No pMPC)")
    parser.add_argument("--terrain", choices=TERRAINS, default="flat")
    parser.add_argument("--speed", default="0.4", help="v_p in m/s, or 'alternating' (0.3/0.7 every 5 m)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--samples", type=float, default=480.0, help="target sample duration, s")
    parser.add_argument("--frequencies", type=int, default=100, help="LGM-FF frequencies M")
    parser.add_argument("--plan-phases", choices=PLAN_PHASES, default="both",
                        help="plan in both phases (paper), only in SS with u* in DS, or only in DS "
                             "with u* in SS (option L8)")
    parser.add_argument("--ds-lookahead", type=int, default=0, metavar="H",
                        help="option L14: choose each DS kick with a learned model of the Eq. (21) loss "
                             "over the next H steps (default 0: the paper's DS pMPC)")
    parser.add_argument("--horizon", type=int, default=3, metavar="H",
                        help="option L32: the pMPC horizon in steps (default 3, Sec. III-D)")
    parser.add_argument("--explore-noise", type=float, default=0.0, metavar="SIGMA",
                        help="option L11: add U(-SIGMA*delta, SIGMA*delta) to every learning trial's "
                             "controls (default 0: the paper)")
    parser.add_argument("--ustar-kick-offset", type=float, default=0.0, metavar="C",
                        help="ablation L16, with --control-space none: the DS kick is u* + C delta in the "
                             "state-aware box (default 0: the paper's No pMPC)")
    parser.add_argument("--explore-width", type=float, default=1.0, metavar="W",
                        help="option L20: the first trial's draws shrunk toward u* by W (default 1: uniform "
                             "over the state-aware box, the paper)")
    parser.add_argument("--latency", type=float, default=0.0, metavar="MS",
                        help="command latency d, ms (0-25): the command computed from frame t acts from t + d "
                             "(default 0: the idealised replica)")
    parser.add_argument("--predict", choices=PREDICTORS, default="none",
                        help="constant-rate: u*, holds and box from the frame extrapolated by the latency "
                             "('u* + predictor' with --control-space none, L19); learned: from the frame "
                             "predicted by a learned model of the frame's dynamics (L26); "
                             "constant-acceleration: extrapolated at constant acceleration (L27); "
                             "none: from the latest frame")
    parser.add_argument("--predict-switch", choices=SWITCH_PREDICTORS, default="none",
                        help="with a latency, the phase each command is computed for: constant-rate (L23): "
                             "the phase when it acts, lift-off from the support force's rate, touchdown from "
                             "the swing foot's extrapolated height; learned (L24): the next frame's phase by "
                             "a classifier fitted on the run's own switches; ds-duration (L25): lift-off from "
                             "the second DS step on, touchdown as L23; frame (L28), learned-frame (L29): "
                             "with --predict learned; learned-liftoff (L30): L24's lift-off read at P > 0.15, "
                             "touchdown as L23 in the frame u* is computed from; learned-liftoff-eval (L31): "
                             "learning trials as learned, evaluations as learned-liftoff; none: the latest "
                             "frame's phase (papers/kuo2023_eed/deviations.md)")
    parser.add_argument("--servo-lag", type=float, default=0.0, metavar="MS",
                        help="deviation L22: the at-action samples and the plan's start d + MS after the "
                             "frame, MS the servo's lag (default 0: the paper; python -m eed.studies.servo_lag "
                             "measures it)")
    parser.add_argument("--transitions", choices=TRANSITIONS, default="at-action",
                        help="with a latency, the models' samples: at-action: the states when a command "
                             "starts and stops acting, interpolated (L18); in-flight: the frames, with the "
                             "command in flight as a model input (L21)")
    parser.add_argument("--spring-damping", type=float, default=None,
                        help="override the replica's spring damping, N m s/rad (harder conditions)")
    parser.add_argument("--initial-speed", type=float, default=None,
                        help="start speed of every trial, m/s (default: nominal DS entry speed +-15%%, "
                             "deviation L1; 0 = from rest)")
    parser.add_argument("--target-distance", type=float, default=20.0, help="m (Sec. III-D: 20 m)")
    parser.add_argument("--out", default=None, help="run directory (default: runs/<state>-<seed>)")
    parser.add_argument("--resume", default=None, metavar="DIR", help="continue a run after a crash")
    parser.add_argument("--json", action="store_true", help="print one JSON summary at the end")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--view", action="store_true", help="live browser view (viser)")
    parser.add_argument("--host", default="127.0.0.1", help="viewer host (default loopback)")
    parser.add_argument("--port", type=int, default=8080, help="viewer port")
    parser.add_argument("--max-seconds", type=float, default=None,
                        help="stop the viewer (and the run) after this many seconds")
    parser.add_argument("--robot", default=None, metavar="ADDRESS",
                        help="learn on a robot (or the emulator) at HOST:PORT instead of the replica")
    add_retired(parser)


class _Retired(argparse.Action):
    """A retired option's flag: refused, saying where its result is."""

    def __call__(self, parser, namespace, values, option_string=None):
        parser.error(retired_message(self.dest))


def add_retired(parser) -> None:
    """The flags of retired options (``eed.learning.config.RETIRED``), hidden from --help."""
    for field_name, (_, _, flag) in RETIRED.items():
        parser.add_argument(flag, dest=field_name, nargs="?", action=_Retired, help=argparse.SUPPRESS)


def config_from_args(args) -> LearnConfig:
    return LearnConfig(state=args.state, control_space=args.control_space, terrain=args.terrain,
                       speed=args.speed, seed=args.seed, samples_s=args.samples,
                       n_frequencies=args.frequencies, target_distance=args.target_distance,
                       spring_damping=args.spring_damping, initial_speed=args.initial_speed,
                       plan_phases=args.plan_phases, explore_noise=args.explore_noise,
                       ds_lookahead=args.ds_lookahead, ustar_kick_offset=args.ustar_kick_offset,
                       command_latency=args.latency, predict=args.predict,
                       explore_width=args.explore_width, transitions=args.transitions,
                       servo_lag=args.servo_lag, predict_switch=args.predict_switch, horizon=args.horizon)


def run(args) -> int:
    from eed.learning.mbrl import Learner
    from eed.learning.rundir import RunDir
    from eed.options import controls

    try:
        if args.resume:
            out = RunDir(args.resume)
            config = out.config()
        else:
            config = config_from_args(args)
            out = RunDir(args.out or Path("runs") / f"{config.state}-{config.control_space}-{config.seed}")
    except (ValueError, FileNotFoundError) as exc:
        print(f"eed learn: {exc}", file=sys.stderr)
        return 2
    env = None
    if args.robot:
        try:
            from hardware.learning import robot_env
        except ImportError as exc:
            print(f"eed learn --robot: the hardware layer is not available ({exc})", file=sys.stderr)
            return 2
        env = robot_env(args.robot, log_path=Path(out.path) / "hardware.eedlog")
    else:
        from eed.learning.mbrl import make_env
        env = make_env(config)  # the replica with this run's terrain and spring damping
    viewer = None
    on_step = env.log_step if hasattr(env, "log_step") else None  # planner outputs into the robot log
    if args.view:
        from viz.live import start_live_view
        viewer = start_live_view(host=args.host, port=args.port, max_seconds=args.max_seconds, env=env)

        def on_step(record):
            if hasattr(env, "log_step"):
                env.log_step(record)
            viewer.push(record)
            viewer.hold()  # the page's E-STOP halts the simulated run here (a robot's: the safety layer)
            if viewer.expired:
                raise StopRequested(f"--max-seconds {args.max_seconds} reached")
    try:
        learner = Learner(config, out, env=env, progress=not args.quiet, on_step=on_step,
                          resume=bool(args.resume), controls=controls(config))
    except (ValueError, FileExistsError, FileNotFoundError) as exc:
        print(f"eed learn: {exc}", file=sys.stderr)
        if viewer is not None:
            viewer.stop()
        return 2
    try:
        summary = learner.run()
    except (KeyboardInterrupt, StopRequested) as exc:
        why = "interrupted" if isinstance(exc, KeyboardInterrupt) else str(exc)
        print(f"\need learn: {why}; samples are saved. Continue with: eed learn --resume {out.path}",
              file=sys.stderr)
        return 130 if isinstance(exc, KeyboardInterrupt) else 0
    finally:
        if viewer is not None:
            viewer.stop()
        if hasattr(env, "close"):
            env.close()
    if args.json:
        print(json.dumps(summary))
    else:
        ev = summary["evaluation"]
        print(f"{summary['samples_s']:.1f} s of samples in {summary['wall_s']:.1f} s; "
              f"{sum(t['success'] for t in summary['trials'])}/{len(summary['trials'])} trials reached "
              f"the target; evaluation: {ev['distance_m']:.2f} m ({ev['reason']}). Run saved in {out.path}")
    return 0
