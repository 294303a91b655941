"""Configuration of one MBRL run (Sec. III-D, V-A): what the CLI's flags set.

The paper-faithful defaults are ours: energy state, state-aware control space, flat ground, v_p =
0.4 m/s, 480 s of samples. Options beyond the paper are named fields (``state_extra`` ...) listed in
``papers/kuo2023_eed/deviations.md``; their defaults keep the paper's method.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

from eed.params import RobotParams, param

STATES = ("eed", "tde2", "standard")
CONTROL_SPACES = ("state-aware", "full", "none")
PLAN_PHASES = ("both", "ss", "ds")
PREDICTORS = ("none", "constant-rate", "learned", "constant-acceleration")
TRANSITIONS = ("at-action", "in-flight")
SWITCH_PREDICTORS = ("none", "constant-rate", "learned", "ds-duration", "frame", "learned-frame",
                     "learned-liftoff", "learned-liftoff-eval")
TERRAINS = ("flat", "rough10", "rough15")


@dataclass(frozen=True)
class LearnConfig:
    """One learning run. Field metadata: symbol, unit, source."""

    state: str = param("eed", "x", "-", "Sec. V-A1: eed (Eq. 16), tde2 (Eq. 32) or standard (Eq. 31)")
    control_space: str = param(
        "state-aware", "U'", "-",
        "Sec. V-A2: state-aware (Eq. 24-30), full (actuator range: 'standard pMPC') or none ('No pMPC')")
    terrain: str = param("flat", "-", "-", "Sec. V-A3: flat, rough10 (0-10 mm), rough15 (0-15 mm)")
    speed: str = param("0.4", "v_p", "m/s", "Sec. IV-C1 / V-A3: a speed, or 'alternating' (0.3/0.7 every 5 m)")
    seed: int = param(0, "-", "-", "chosen here: seeds the model's frequencies, terrain and starts")
    samples_s: float = param(480.0, "-", "s", "Sec. V-A: target sample duration 480 s in simulation")
    n_frequencies: int = param(100, "M", "-", "chosen here (issue: LGM-FF): M = 100 beat 40 on replica data")
    target_distance: float = param(20.0, "-", "m", "Sec. III-D: 20 m")
    max_trial_s: float = param(
        60.0, "-", "s", "chosen here: a trial that neither falls nor arrives ends after 60 s")
    initial_speed: float | None = param(
        None, "v_0", "m/s",
        "interpretation L1 (the paper does not say how trials start): None starts each trial in the DS "
        "stance moving at the gait's nominal DS entry speed sqrt(2 (E* - E_g,stance) / m) (~0.70 m/s, "
        "the energy Eq. (8) assumes) times U(0.85, 1.15) from the trial's seed; a number fixes the "
        "speed (0 = from rest: Eq. 25 then asks for a 2.7 J kick)")
    plan_phases: str = param(
        "both", "-", "-",
        "Sec. III-D plans in both phases ('both'); 'ss' or 'ds' plans in that phase only, u* in the "
        "other (option L8, papers/kuo2023_eed/deviations.md)")
    explore_noise: float = param(
        0.0, "sigma", "delta",
        "0 = the paper; > 0: learning trials add U(-sigma delta, sigma delta) to the planned controls "
        "(option L11)")
    ds_lookahead: int = param(
        0, "H_L", "steps",
        "0 = the paper (the DS kick planned with the DS model); > 0: the kick from a learned model of "
        "the Eq. (21) loss over the next H_L steps (option L14)")
    horizon: int = param(
        3, "H", "steps",
        "Sec. III-D: the pMPC horizon H = 3 (75 ms); > 3: a longer horizon (option L32: with a command "
        "latency, a planner with the replica as its model falls with H = 3 and walks with H = 8)")
    ustar_kick_offset: float = param(
        0.0, "c_k", "delta",
        "0 = 'No pMPC' applies u*; != 0 with control space 'none': the DS kick is u* + c_k delta, no "
        "learning (ablation L16)")
    spring_damping: float | None = param(
        None, "c", "N m s/rad", "replica default when None (eed.sim.robot.ReplicaParams); set for the harder condition")
    explore_width: float = param(
        1.0, "w", "-",
        "1 = the paper's first trial (uniform draws over the state-aware box, interpretation L4); < 1: "
        "the draws shrunk toward u* by w (option L20)")
    command_latency: float = param(
        0.0, "d", "ms",
        "the loop's command latency: a command computed from frame t acts from t + d "
        "(eed.sim.robot.ReplicaParams.command_latency on the replica; on a robot, what `eed hardware "
        "report` measures). The agent computes each command for the period in which it acts. 0 = the "
        "idealised loop, with its published numbers")
    predict: str = param(
        "none", "-", "-",
        "'constant-rate': u*, the holds and the box from the frame extrapolated by the latency at its "
        "measured rates (with control_space 'none': the 'u* + predictor' baseline; option L19 with the "
        "learners); 'none': from the latest frame, as the paper; 'learned': from the frame at t + d "
        "predicted by a model of the frame's dynamics fitted after every trial on the run's own logs "
        "(option L26; L19's frame until it is fitted); 'constant-acceleration': extrapolated at the "
        "rates and the accelerations between the last two frames (option L27, nothing learned: the "
        "hand-made control of L26)")
    predict_switch: str = param(
        "none", "-", "-",
        "'constant-rate': with a command latency, each command is computed for the phase the gait "
        "will be in when it acts: lift-off from the support foot's force extrapolated at its rate, "
        "touchdown from the swing foot's height extrapolated at the legs' rates (option L23); 'none': "
        "the phase of the latest frame, as the paper; 'learned': the phase the next frame will read, by a "
        "classifier of the phase switches fitted after every trial on the run's own logs (option L24); "
        "'ds-duration': lift-off predicted from the second DS step on, touchdown as L23, nothing learned "
        "(the hand-made control of L24, option L25); 'frame': the phase the switching rule reads in the "
        "foot forces the learned frame model predicts for when the command acts (option L28; needs "
        "predict 'learned'); 'learned-frame': as 'learned', the classifier also given the leg's state at "
        "t + d in the learned frame (option L29; needs predict 'learned'); 'learned-liftoff': lift-off by "
        "L24's classifier when its probability exceeds 0.15 (a lift-off met late costs more than one met "
        "early), touchdown as L23 read in the frame at t + d the agent computes u* from (option L30); "
        "'learned-liftoff-eval': the learning trials as 'learned', the evaluations as 'learned-liftoff' "
        "(option L31)")
    servo_lag: float = param(
        0.0, "tau", "ms",
        "0 = the paper; > 0: the at-action samples (L18) and the plan's start are taken d + tau after "
        "the frame (at most one period), tau the servo's lag behind its command (deviation L22; "
        "measured by `python -m eed.studies.servo_lag`: 8.5-9.4 ms on the replica)")
    transitions: str = param(
        "at-action", "-", "-",
        "with a command latency, the samples the models learn: 'at-action' pairs the states at the "
        "moments a command starts and stops acting, interpolated between frames (deviation L18); "
        "'in-flight' pairs the frames, with the command in flight as a model input (deviation L21; at "
        "0 ms it still adds the previous command, which the servo's lag carries into the period)")

    def __post_init__(self) -> None:
        for name, allowed in (("state", STATES), ("control_space", CONTROL_SPACES),
                              ("terrain", TERRAINS), ("plan_phases", PLAN_PHASES), ("predict", PREDICTORS),
                              ("predict_switch", SWITCH_PREDICTORS),
                              ("transitions", TRANSITIONS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if self.speed != "alternating":
            try:
                v = float(self.speed)
            except ValueError:
                raise ValueError(f"speed must be a number in m/s or 'alternating', got {self.speed!r}") from None
            if not 0.0 < v < 2.0:
                raise ValueError(f"speed must lie in (0, 2) m/s, got {v}")
        if not self.samples_s > 0:
            raise ValueError(f"samples_s must be positive, got {self.samples_s}")
        if not 0.0 <= self.explore_noise <= 1.0:
            raise ValueError(f"explore_noise must lie in [0, 1] (a fraction of delta), got {self.explore_noise}")
        if not 0 <= int(self.ds_lookahead) <= 80 or int(self.ds_lookahead) != self.ds_lookahead:
            raise ValueError(f"ds_lookahead must be an integer number of steps in [0, 80], got {self.ds_lookahead}")
        if self.ds_lookahead and self.plan_phases == "ss":
            raise ValueError("ds_lookahead plans the DS kick: it needs plan_phases 'both' or 'ds', not 'ss'")
        if not 1 <= int(self.horizon) <= 40 or int(self.horizon) != self.horizon:
            raise ValueError(f"horizon must be an integer number of steps in [1, 40], got {self.horizon!r}")
        if not -5.0 <= self.ustar_kick_offset <= 5.0:
            raise ValueError(f"ustar_kick_offset must lie in [-5, 5] (a multiple of delta), got {self.ustar_kick_offset}")
        if self.ustar_kick_offset and self.control_space != "none":
            raise ValueError("ustar_kick_offset shifts the applied u*: it needs control_space 'none'")
        if not (0.0 <= self.command_latency <= 1e3 * RobotParams().dt):
            raise ValueError(f"command_latency must lie in [0, {1e3 * RobotParams().dt:g}] ms (one control "
                             f"period), got {self.command_latency!r}")
        if self.predict_switch in ("frame", "learned-frame") and self.predict != "learned":
            raise ValueError(f"predict_switch {self.predict_switch!r} reads the learned frame model: "
                             f"it needs predict 'learned', got {self.predict!r}")
        if not 0.0 <= self.servo_lag <= 1e3 * RobotParams().dt:
            raise ValueError(f"servo_lag must lie in [0, {1e3 * RobotParams().dt:g}] ms, got {self.servo_lag!r}")
        if not 0.0 < self.explore_width <= 1.0:
            raise ValueError(f"explore_width must lie in (0, 1], got {self.explore_width!r}")
        if self.n_frequencies < 1:
            raise ValueError(f"n_frequencies must be >= 1, got {self.n_frequencies}")

    def options_in_use(self) -> list[str]:
        """The options beyond the paper this config turns on (deviation ids), in ``OPTIONS`` order."""
        return [VALUE_ROWS.get((field_name, getattr(self, field_name)), row) for row, field_name in OPTIONS
                if getattr(self, field_name) != _DEFAULTS[field_name]]

    def planned_phases(self) -> tuple[str, ...]:
        """The phases whose controls are planned (deviation L8: ``plan_phases``)."""
        return {"both": ("DS", "SS"), "ss": ("SS",), "ds": ("DS",)}[self.plan_phases]

    def speed_at(self, distance_m: float) -> float:
        """v_p at a walked distance: the fixed speed, or 0.3 / 0.7 m/s alternating every 5 m (Fig. 10)."""
        if self.speed != "alternating":
            return float(self.speed)
        return 0.3 if int(max(distance_m, 0.0) // 5.0) % 2 == 0 else 0.7

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "LearnConfig":
        data = json.loads(text)
        for key in set(data) & set(RETIRED):
            if data.pop(key) != RETIRED[key][0]:
                raise ValueError(retired_message(key))
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown config keys {sorted(unknown)} (from a newer version?)")
        return cls(**data)


_DEFAULTS = {f.name: f.default for f in dataclasses.fields(LearnConfig)}

OPTIONS = (("L8", "plan_phases"), ("L11", "explore_noise"), ("L14", "ds_lookahead"),
           ("L16", "ustar_kick_offset"), ("L19", "predict"), ("L20", "explore_width"),
           ("L21", "transitions"), ("L22", "servo_lag"),
           ("L23", "predict_switch"), ("L32", "horizon"))
"""The options beyond the paper (deviation row, field): each is a control source in ``eed/options``,
but those the agent reads itself: L19 / L26 / L27, the frame a step is measured from
(``WalkingAgent.acting_frame``; L26's model is fitted by :class:`eed.options.frame.LearnedFrame`),
L23-L25 / L28-L31, the phase a command is computed for (``WalkingAgent.acting_phase``; the classifiers
of L24 and L29-L31 are fitted by :class:`eed.options.switch.LearnedSwitch`), and L21 / L22, the
samples its models learn from (``WalkingAgent.observe``), and L32, the pMPC's horizon
(``WalkingAgent.options``). ``VALUE_ROWS`` names the values with a
row of their own."""

VALUE_ROWS = {("predict_switch", "learned"): "L24", ("predict_switch", "ds-duration"): "L25",
              ("predict", "learned"): "L26", ("predict", "constant-acceleration"): "L27",
              ("predict_switch", "frame"): "L28", ("predict_switch", "learned-frame"): "L29",
              ("predict_switch", "learned-liftoff"): "L30", ("predict_switch", "learned-liftoff-eval"): "L31"}
"""Option values that are a deviation row of their own (field, value): row."""

RETIRED = {
    "fit": ("nlml", "L7", "--fit"),
    "ss_torso_weight": (0.0, "L12", "--ss-torso-weight"),
    "ss_torso_control": (False, "L13", "--ss-torso-control"),
    "look_risk": (0.0, "L15", "--look-risk"),
    "look_width": (1.0, "L15", "--look-width"),
    "look_explore": (0.0, "L17", "--look-explore"),
}
"""Options no published result needs, removed: field -> (the paper's value, deviation row, flag).
A saved config with the paper's value still loads; any other value is refused, saying where the
option's measured result is."""

RETIRED_AT = "99fe5bb"
"""The last commit that has the retired options (their code and the runs that measured them)."""


def retired_message(field_name: str) -> str:
    """Why a retired option is refused, and where its result is."""
    _, row, flag = RETIRED[field_name]
    return (f"{flag} (option {row}) is retired: no published result needs it. Its measured result is in "
            f"papers/kuo2023_eed/results.md (section 'Options beyond the paper') and its deviations.md row "
            f"{row}; the code is at commit {RETIRED_AT}")
