"""How the trials of a saved run fail: does the torso pitch over first, or does the hip drop first?

The termination rules of Sec. III-D say *that* a trial failed (P_z <= 0.35 m: "fall"; P_x_dot <=
-0.75 m/s: "back"), not how. This reads the step logs of a run directory (``eed learn --out DIR``)
and, for every failed trial, finds

* ``theta_T_end``: the torso pitch at the last step (rad; > 0 pitches the front down, convention C1);
* the **torso onset**: the first step of the final excursion of theta_T more than ``band`` rad from
  the trial's own median (the steady walking pitch), and how long before the end it came;
* the hip height (MuJoCo ``qpos[1]`` in simulation, the hip above the ground frame) at the torso onset,
  relative to the trial's median: near 0 means the torso left its walking range while the hip was
  still at walking height -- the torso pitched over first and the hip followed;
* the **last touchdown** before the end (the SS -> DS switch of Sec. IV-C1, ``|F_swg| >= 20 N``): how
  long before the end, after how many SS steps, and where the swing foot was, ``psi^w_swg = psi_swg +
  theta_T`` (> 0: *behind* the hip, convention C1). A landing puts the foot in front (-0.5
  theta_stride = -14 deg); a "touchdown" with the foot behind the hip a few steps after lift-off is the
  swing foot scuffing the ground, which the force rule reads as a landing;
* whether the support foot, too, left the ground (< 1 N, ``log_frame``'s foot forces) in the SS phase
  before that touchdown: a **flight**, the body thrown up by the kick, after which the trailing foot
  lands first.

``eed diagnose DIR --falls`` prints the table and a summary. Pure functions over the logged arrays.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from eed.params import RobotParams

DT = RobotParams().dt
BAND = 0.6
"""rad: an excursion of theta_T this far from the trial's median pitch counts as the torso leaving
its walking range (walking pitch varies by about +-0.2 rad)."""
FLIGHT_N = 1.0
"""N: a support foot force below this is no contact (the touchdown rule itself uses 20 N)."""
HIP_BAND = 0.02
"""m: the hip this far below its median walking height starts its final drop."""
OVER = 1.0
"""rad: |theta_T| beyond this at the end = the torso has pitched over."""


@dataclass(frozen=True)
class Failure:
    trial: int
    reason: str
    steps: int
    theta_T_end: float
    torso_over: bool
    onset_before_end_s: float | None
    hip_drop_at_onset_mm: float | None
    hip_onset_before_end_s: float | None
    """The start of the hip's final drop more than HIP_BAND below its median, before the end."""
    touchdown_before_end_s: float | None = None
    touchdown_psi_w_swg_deg: float | None = None
    """World orientation of the swing leg at the step before the last touchdown (> 0: foot behind)."""
    touchdown_after_ss_steps: int | None = None
    flight_before_touchdown: bool | None = None
    """The support foot carried < FLIGHT_N in some step of the SS phase that ended in that touchdown."""


def final_excursion(signal: np.ndarray, band: float, side: int = 0) -> int | None:
    """Index of the first step of the final run of steps with ``signal - median`` beyond ``band``
    (``side`` 0: either way, -1: below only) that lasts to the end; None if the last step is inside."""
    signal = np.asarray(signal, dtype=float)
    if signal.size == 0:
        return None
    dev = signal - np.median(signal)
    out = np.abs(dev) > band if side == 0 else dev < -band
    if not out[-1]:
        return None
    inside = np.flatnonzero(~out)
    return int(inside[-1] + 1) if inside.size else 0


def torso_onset(theta_T: np.ndarray, band: float = BAND) -> int | None:
    """Start of the final excursion of theta_T more than ``band`` rad from the trial's median."""
    return final_excursion(theta_T, band)


def last_touchdown(phase, psi_w_swg) -> tuple[int, float, int | None] | None:
    """``(step, psi^w_swg in deg at the step before it, SS steps since the last lift-off)`` of the
    last SS -> DS switch of a trial's phase log (0 = DS, 1 = SS), or None without one."""
    phase = np.asarray(phase)
    td = np.flatnonzero((phase[1:] == 0) & (phase[:-1] == 1)) + 1
    if td.size == 0:
        return None
    k = int(td[-1])
    lift = np.flatnonzero((phase[1:] == 1) & (phase[:-1] == 0)) + 1
    lift = lift[lift < k]
    return k, float(np.degrees(psi_w_swg[k - 1])), int(k - lift[-1]) if lift.size else None


def flight_before(phase, F_support, touchdown: int) -> bool:
    """Did the support foot force drop below FLIGHT_N in the SS phase that ended at ``touchdown``?"""
    phase = np.asarray(phase)
    lift = np.flatnonzero((phase[1:] == 1) & (phase[:-1] == 0)) + 1
    lift = lift[lift < touchdown]
    start = int(lift[-1]) if lift.size else 0
    return bool(np.any(np.asarray(F_support)[start:touchdown] < FLIGHT_N))


def classify(theta_T, hip_z=None, reason: str = "fall", trial: int = 0, band: float = BAND,
             phase=None, psi_w_swg=None, F_support=None) -> Failure:
    """One failed trial from its per-step torso pitch (and hip height, m, when simulated; phase log
    and swing-leg world orientation for the last touchdown)."""
    theta_T = np.asarray(theta_T, dtype=float)
    k = torso_onset(theta_T, band)
    drop = hip_k = None
    if hip_z is not None:
        hip_z = np.asarray(hip_z, dtype=float)
        hip_k = final_excursion(hip_z, HIP_BAND, side=-1)
        if k is not None:
            drop = float(1e3 * (np.median(hip_z) - hip_z[k]))
    before = lambda i: None if i is None else float((theta_T.size - i) * DT)  # noqa: E731
    td = last_touchdown(phase, np.asarray(psi_w_swg, dtype=float)) if phase is not None else None
    return Failure(trial=trial, reason=reason, steps=int(theta_T.size), theta_T_end=float(theta_T[-1]),
                   torso_over=bool(abs(theta_T[-1]) > OVER), onset_before_end_s=before(k),
                   hip_drop_at_onset_mm=drop, hip_onset_before_end_s=before(hip_k),
                   touchdown_before_end_s=None if td is None else before(td[0]),
                   touchdown_psi_w_swg_deg=None if td is None else td[1],
                   touchdown_after_ss_steps=None if td is None else td[2],
                   flight_before_touchdown=(None if td is None or F_support is None
                                            else flight_before(phase, F_support, td[0])))


def run_failures(run_dir, band: float = BAND) -> list[Failure]:
    """Every trial of a run directory that ended in "fall" or "back"."""
    from eed.learning.rundir import RunDir
    from eed.states import STATE_FORMULATIONS

    rd = RunDir(run_dir)
    layout = STATE_FORMULATIONS[rd.config().state]
    reasons = {int(m["trial"]): str(m.get("reason")) for m in rd.metrics() if "trial" in m}
    out = []
    for f in rd.trial_files():
        trial = int(Path(f).stem.split("_")[-1])
        if reasons.get(trial) not in ("fall", "back"):
            continue
        with np.load(f) as z:
            if "log_x" not in z.files or z["log_x"].shape[0] < 2:
                continue
            x = z["log_x"]
            theta_T = x[:, layout.index("theta_T")]
            hip = z["log_qpos"][:, 1] if "log_qpos" in z.files and z["log_qpos"].ndim == 2 else None
            phase = z["log_phase"] if "log_phase" in z.files else None
            F_sup = None
            if "log_frame" in z.files and "log_support" in z.files:
                # log_frame ends with the two foot forces (eed.observation.FRAME_FIELDS)
                F_sup = np.abs(z["log_frame"][np.arange(x.shape[0]), 18 + z["log_support"].astype(int)])
        out.append(classify(theta_T, hip, reasons[trial], trial, band, phase,
                            x[:, layout.index("psi_swg")] + theta_T, F_sup))
    return out


def summary(failures: list[Failure]) -> dict:
    """Counts and medians over failures (of one or several runs)."""
    n = len(failures)
    onset = [f.onset_before_end_s for f in failures if f.onset_before_end_s is not None]
    drop = [f.hip_drop_at_onset_mm for f in failures if f.hip_drop_at_onset_mm is not None]
    return {"failures": n, "torso_over": sum(f.torso_over for f in failures),
            "with_onset": len(onset),
            "onset_before_end_s_median": float(np.median(onset)) if onset else None,
            "hip_drop_at_onset_mm_median": float(np.median(drop)) if drop else None,
            "hip_drop_at_onset_mm_p90": float(np.percentile(drop, 90)) if drop else None,
            "torso_first": sum(1 for f in failures if f.onset_before_end_s is not None
                               and (f.hip_onset_before_end_s is None
                                    or f.onset_before_end_s > f.hip_onset_before_end_s)),
            "hip_first": sum(1 for f in failures if f.hip_onset_before_end_s is not None
                             and (f.onset_before_end_s is None
                                  or f.hip_onset_before_end_s > f.onset_before_end_s)),
            "touchdown_foot_behind": sum(1 for f in failures if f.touchdown_psi_w_swg_deg is not None
                                         and f.touchdown_psi_w_swg_deg > 0.0),
            "touchdown_after_ss_steps_median": _median([f.touchdown_after_ss_steps for f in failures]),
            "flight_before_touchdown": sum(1 for f in failures if f.flight_before_touchdown),
            "touchdown_before_end_s_median": _median([f.touchdown_before_end_s for f in failures])}


def _median(values):
    v = [x for x in values if x is not None]
    return float(np.median(v)) if v else None


def format_failures(failures: list[Failure]) -> str:
    lines = [f"{'trial':>5s} {'reason':6s} {'steps':>5s} {'theta_T end':>11s} {'over':>4s} "
             f"{'torso onset (s before end)':>26s} {'hip drop then (mm)':>18s} {'hip onset (s before end)':>24s}"
             f" {'last touchdown: s before end, psi^w_swg (deg), SS steps':>56s}"]
    for f in failures:
        onset = "-" if f.onset_before_end_s is None else f"{f.onset_before_end_s:.3f}"
        drop = "-" if f.hip_drop_at_onset_mm is None else f"{f.hip_drop_at_onset_mm:.1f}"
        hip = "-" if f.hip_onset_before_end_s is None else f"{f.hip_onset_before_end_s:.3f}"
        td = ("-" if f.touchdown_psi_w_swg_deg is None else
              f"{f.touchdown_before_end_s:.3f}, {f.touchdown_psi_w_swg_deg:+.1f}, {f.touchdown_after_ss_steps}")
        lines.append(f"{f.trial:5d} {f.reason:6s} {f.steps:5d} {f.theta_T_end:11.2f} "
                     f"{'yes' if f.torso_over else 'no':>4s} {onset:>26s} {drop:>18s} {hip:>24s} {td:>56s}")
    s = summary(failures)
    lines.append(f"\n{s['failures']} failed trials; torso pitched over (|theta_T| > {OVER} rad) at the end "
                 f"in {s['torso_over']}; torso left its walking range (> {BAND} rad from the trial's median) "
                 f"before the end in {s['with_onset']}, median {s['onset_before_end_s_median']} s before "
                 f"the end, with the hip {s['hip_drop_at_onset_mm_median']} mm (median) below its walking "
                 f"height at that moment; the torso left first in {s['torso_first']}, the hip dropped "
                 f"({HIP_BAND * 1e3:.0f} mm below its median) first in {s['hip_first']}; the last "
                 f"touchdown before the end had the swing foot behind the hip (a scuff, not a landing) "
                 f"in {s['touchdown_foot_behind']}, median {s['touchdown_after_ss_steps_median']} SS steps "
                 f"after lift-off and {s['touchdown_before_end_s_median']} s before the end; the support foot "
                 f"had left the ground too (a flight) in the SS before it in {s['flight_before_touchdown']}")
    return "\n".join(lines)


def to_dicts(failures: list[Failure]) -> list[dict]:
    return [asdict(f) for f in failures]
