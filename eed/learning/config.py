"""Configuration of one MBRL run (Sec. III-D, V-A): what the CLI's flags set.

The paper-faithful defaults are ours: energy state, state-aware control space, flat ground, v_p =
0.4 m/s, 480 s of samples. Options beyond the paper are named fields (``state_extra`` ...) listed in
``papers/kuo2023_eed/deviations.md``; their defaults keep the paper's method.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

from eed.params import param

STATES = ("eed", "tde2", "standard")
CONTROL_SPACES = ("state-aware", "full", "none")
FITS = ("nlml", "fixed-lengthscales")
PLAN_PHASES = ("both", "ss", "ds")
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
    fit: str = param(
        "nlml", "-", "-",
        "issue (LGM-FF): 'nlml' fits lengthscales, signal and noise by marginal likelihood; "
        "'fixed-lengthscales' (option, deviation L7) keeps every lengthscale at sqrt(E) of the normalised "
        "inputs (LGM-FF's start value) and fits signal and noise only (model_quality.md: the search was unstable)")
    plan_phases: str = param(
        "both", "-", "-",
        "Sec. III-D plans in both phases ('both'); 'ss' (option, deviation L8) applies u* in DS and plans "
        "only in SS (walking-notes: DS lasts 1-3 steps and no model predicted the DS energy sum); 'ds' "
        "(option, L8) plans only in DS and applies u* in SS (the oracle's SS)")
    explore_noise: float = param(
        0.0, "sigma", "delta",
        "0 = the paper (controls are the plan or u*); > 0 (option, deviation L11): in every learning "
        "trial the applied control is the plan or u* plus U(-sigma delta, +sigma delta) per control "
        "dimension, clipped into the box, so that the control is not a function of the state in the "
        "data (model_quality.md section 7: the learned response to the controls had the wrong sign); "
        "evaluation trials never add noise")
    ss_torso_weight: float = param(
        0.0, "w_T", "-",
        "0 = Eq. (23) as printed; > 0 (option, deviation L12): the SS loss gains a term "
        "-w_T exp(-|theta_T* - theta_T|), theta_T* = -5 deg (Sec. IV-C3), beside the two 0.5-weighted "
        "swing terms (tried because falls on rough ground end with the torso pitched over; measured worse than "
        "No pMPC with L13, results.md 'Session 3')")
    ss_torso_control: bool = param(
        False, "-", "-",
        "False = Eq. (22): the SS controls are the swing leg's; True (option, deviation L13): the support "
        "hip rate psi_sup_dot is a third SS control, in a box of +-delta around the torso hold "
        "K_T (theta_T - theta_T*), learned and planned like the others (tried because falls on rough "
        "ground end with the torso pitched over, which the swing controls barely move; measured: 1/30 "
        "walks vs No pMPC's 11/30 on 0-15 mm, results.md 'Session 3')")
    ds_lookahead: int = param(
        0, "H_L", "steps",
        "0 = the paper (the DS kick is planned with the DS model, Eq. 2); > 0 (option, deviation L14): "
        "the kick is the best of 25 in the state-aware box by a learned model of the Eq. (21) loss of "
        "each of the next H_L steps on the leg supporting it (eed.model.lookahead; tried because the "
        "replica-as-model oracle gained +30-40 points only with H = 16 steps scored across the lift-off)")
    look_risk: float = param(
        0.0, "kappa", "-",
        "0 = L14's choice by the summed predicted loss; > 0 (option, deviation L15): by the summed "
        "mean + kappa * sqrt(summed variance), so that a kick far from the data, whose predicted loss "
        "reverts to the prior mean, does not look better than the sampled ones (needs ds_lookahead)")
    look_width: float = param(
        1.0, "w_L", "delta",
        "1 = L14 searches the state-aware box u* +- delta (Eq. 29); > 1 (option, deviation L15): "
        "u* +- w_L delta, intersected with the actuator range, and the learning trials' dither is "
        "clipped into that box (needs ds_lookahead)")
    look_explore: float = param(
        0.0, "epsilon", "-",
        "0 = L14's learning trials kick as chosen (plus L11's dither); > 0 (option, deviation L17): in a "
        "learning trial each DS kick is drawn uniformly from the state-aware box with probability "
        "epsilon, else chosen by the model (needs ds_lookahead; evaluation trials never explore). Tried "
        "because L14 with a +-0.5 delta dither leaves ~90 % of its planned DS kicks in the top quarter of "
        "the box, where its choices sit, so it cannot learn where a harder kick is better (results.md "
        "'Session 11')")
    ustar_kick_offset: float = param(
        0.0, "c_k", "delta",
        "0 = 'No pMPC' applies u* (Sec. V-A2); != 0 (ablation, deviation L16): with control_space 'none' "
        "the DS kick is u* + c_k delta, clipped into the state-aware box (no learning): the fixed rule "
        "that the learned L14 kick model's choices amount to on 0-15 mm ground (it picks the box's soft "
        "edge u* + delta in 87 % of DS states; results.md 'Session 11'). |c_k| > 1 clips into the box "
        "widened to u* +- |c_k| delta (intersected with the actuator range): how success depends on a "
        "fixed kick bias beyond the box (results.md 'Session 12')")
    spring_damping: float | None = param(
        None, "c", "N m s/rad", "replica default when None (eed.sim.robot.ReplicaParams); set for the harder condition")

    def __post_init__(self) -> None:
        for name, allowed in (("state", STATES), ("control_space", CONTROL_SPACES),
                              ("terrain", TERRAINS), ("fit", FITS), ("plan_phases", PLAN_PHASES)):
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
        if not (0.0 <= self.ss_torso_weight < float("inf")):
            raise ValueError(f"ss_torso_weight must be finite and >= 0, got {self.ss_torso_weight}")
        if not 0 <= int(self.ds_lookahead) <= 80 or int(self.ds_lookahead) != self.ds_lookahead:
            raise ValueError(f"ds_lookahead must be an integer number of steps in [0, 80], got {self.ds_lookahead}")
        if self.ds_lookahead and self.plan_phases == "ss":
            raise ValueError("ds_lookahead plans the DS kick: it needs plan_phases 'both' or 'ds', not 'ss'")
        if not 0.0 <= self.look_risk < float("inf"):
            raise ValueError(f"look_risk must be finite and >= 0, got {self.look_risk}")
        if not 1.0 <= self.look_width <= 5.0:
            raise ValueError(f"look_width must lie in [1, 5] (a multiple of delta), got {self.look_width}")
        if (self.look_risk or self.look_width != 1.0) and not self.ds_lookahead:
            raise ValueError("look_risk and look_width shape the lookahead kick: they need ds_lookahead > 0")
        if not 0.0 <= self.look_explore <= 1.0:
            raise ValueError(f"look_explore must lie in [0, 1] (a probability), got {self.look_explore}")
        if self.look_explore and not self.ds_lookahead:
            raise ValueError("look_explore explores the lookahead kick: it needs ds_lookahead > 0")
        if not -5.0 <= self.ustar_kick_offset <= 5.0:
            raise ValueError(f"ustar_kick_offset must lie in [-5, 5] (a multiple of delta), got {self.ustar_kick_offset}")
        if self.ustar_kick_offset and self.control_space != "none":
            raise ValueError("ustar_kick_offset shifts the applied u*: it needs control_space 'none'")
        if self.n_frequencies < 1:
            raise ValueError(f"n_frequencies must be >= 1, got {self.n_frequencies}")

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
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown config keys {sorted(unknown)} (from a newer version?)")
        return cls(**data)
