"""Scripted walking with the theoretical controls ("No pMPC", Sec. V-A2) on the MuJoCo replica.

A diagnostic of the gait pieces working together, not a learner: each 40 Hz step measures the robot
(:func:`eed.states.measure`), applies u* of Eq. (25)-(28) made feasible
(:func:`eed.gait.problem.theoretical_control`), adds the PD holds and clamps
(:func:`eed.gait.controller.control`), and switches phases on the foot forces
(:class:`eed.gait.phases.PhaseTracker`). The command is applied at once (no planning delay).

``python -m eed.gait.scripted --seeds 4 --speeds 0.0,0.2,0.4,0.6 [--damping 1.41] [--json]``
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from eed.gait import controller as ctl
from eed.gait.phases import DS, PhaseTracker
from eed.gait.problem import step_problem, theoretical_control
from eed.gait.reference import swing_reference
from eed.params import DEG, RobotParams
from eed.states import EnergyState, measure

_R = RobotParams()


def run_trial(env, seed: int = 0, initial_speed: float = 0.3, max_time: float = 30.0,
              gains: ctl.HoldGains = ctl.HoldGains(), robot: RobotParams = _R,
              act_guard: bool = True, explore: float = 0.0, explore_seed: int = 0) -> dict:
    """One trial of the theoretical controls on ``env`` (an :class:`eed.sim.env.WalkerEnv`) until a
    termination condition of Sec. III-D or ``max_time`` seconds. Returns the measured metrics.
    ``act_guard``: the DS knee guard watches the actuator-side phi (else the measured phi).
    ``explore`` > 0: instead of u*, draw each control uniformly from the state-aware box with
    ``delta = explore`` (what a planner with an uninformative model could pick; ``explore_seed``)."""
    rng = np.random.default_rng(explore_seed)
    frame = env.reset(seed=seed, initial_speed=initial_speed)
    left, right = measure(frame, 0, robot), measure(frame, 1, robot)
    tracker = PhaseTracker.start(left.sup.psi_w, right.sup.psi_w, frame.F_foot)
    n = n_sat = touchdowns = 0
    theta_T, err_phi, err_psi = [], [], []
    reason = None
    while frame.t < max_time:
        m = measure(frame, tracker.support, robot)
        x = EnergyState.from_measurements(m).to_vector()
        rate = m.sup.psi_dot + frame.theta_T_dot
        guard = float(ctl.actuator_inner_angles(frame, robot)[tracker.support]) if act_guard else None
        if explore > 0.0:
            box = step_problem(tracker.phase, x, EnergyState, rate, H=1, delta=explore, robot=robot,
                               phi_sup_act=guard).box
            u = rng.uniform(box.lo[0], box.hi[0])
        else:
            u = theoretical_control(tracker.phase, x, EnergyState, rate, robot=robot, phi_sup_act=guard)
        cmd = ctl.task_command(tracker.state, m, u, gains, robot,
                               phi_act=ctl.actuator_inner_angles(frame, robot))
        n_sat += bool(np.any(np.abs(ctl.actuator_velocities(cmd, tracker.support)) > robot.u_max))
        if tracker.phase != DS:
            ref = swing_reference(m.sup.psi_w)
            err_phi.append(float(ref.phi) - m.swg.phi)
            err_psi.append(float(ref.psi_w) - m.swg.psi_w)
        frame = env.step(ctl.actuator_commands(cmd, tracker.support, frame.theta, robot))
        n += 1
        theta_T.append(frame.theta_T)
        if tracker.update(frame.F_foot) and tracker.phase == DS:
            touchdowns += 1
        reason = env.termination()
        if reason:
            break
    return {
        "seed": seed, "initial_speed": initial_speed, "time_s": round(frame.t, 3),
        "distance_m": round(float(frame.extras["distance"]), 3), "steps": touchdowns,
        "reason": reason or "time", "saturated_fraction": round(n_sat / max(n, 1), 3),
        "swing_rms_phi_deg": round(float(np.sqrt(np.mean(np.square(err_phi or [0.0])))) / DEG, 2),
        "swing_rms_psi_w_deg": round(float(np.sqrt(np.mean(np.square(err_psi or [0.0])))) / DEG, 2),
        "theta_T_mean_deg": round(float(np.mean(theta_T)) / DEG, 2),
        "theta_T_max_abs_deg": round(float(np.max(np.abs(theta_T))) / DEG, 2),
    }


def main(argv=None) -> int:
    """Run a batch of scripted trials and print one line (or JSON) per trial."""
    from eed.sim.env import WalkerEnv
    from eed.sim.robot import ReplicaParams

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=1, help="number of seeds (terrain draws; exploration draws with --explore)")
    parser.add_argument("--speeds", default="0.0,0.2,0.4,0.6", help="initial hip speeds, m/s")
    parser.add_argument("--damping", type=float, default=None, help="spring damping, N m s/rad")
    parser.add_argument("--max-time", type=float, default=30.0, help="trial length cap, s")
    parser.add_argument("--measured-guard", action="store_true",
                        help="DS knee guard on the measured phi instead of the actuator-side phi")
    parser.add_argument("--explore", type=float, default=0.0,
                        help="draw controls uniformly from the state-aware box of this delta instead of u*")
    parser.add_argument("--length-hold", choices=ctl.LENGTH_HOLDS, default=ctl.HoldGains().length_hold,
                        help="leg-length holds on the actuator-side or the spring-inclusive phi")
    parser.add_argument("--torso-feedforward", action="store_true",
                        help="feed the support leg's rotation rate forward in the torso hold (G11)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    replica = ReplicaParams() if args.damping is None else ReplicaParams(spring_damping=args.damping)
    env = WalkerEnv(replica=replica)
    gains = ctl.HoldGains(length_hold=args.length_hold, torso_feedforward=args.torso_feedforward)
    rows = [run_trial(env, seed, float(v), args.max_time, gains=gains, act_guard=not args.measured_guard,
                      explore=args.explore, explore_seed=seed)
            for seed in range(args.seeds) for v in args.speeds.split(",")]
    summary = {"spring_damping": replica.spring_damping, "length_hold": args.length_hold,
               "torso_feedforward": args.torso_feedforward, "trials": rows,
               "reached_20m": sum(r["reason"] == "target" for r in rows), "n": len(rows)}
    if args.json:
        print(json.dumps(summary))
    else:
        for r in rows:
            print(r)
        print(f"spring damping {replica.spring_damping}: {summary['reached_20m']}/{len(rows)} reached 20 m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
