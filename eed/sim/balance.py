"""Work-energy balance of the replica: ``Delta E = W_act + W_damp + W_fric + W_limit + W_contact``.

``E`` is MuJoCo's mechanical energy ``E_potential + E_kinetic`` (gravity, the four springs of Eq. 38
with ``K = diag(150 N m/rad)``, kinetic energy including the rotor armature). Every other generalized
force is non-conservative and its work over one physics step of length h is taken at the step's
mean velocity, ``h f . (v_n + v_{n+1}) / 2``:

* ``actuator``: ``qfrc_actuator`` (the intvelocity servos: the only energy source, Eq. 5),
* ``damping``: ``qfrc_damper`` (spring, knee and rotor damping),
* ``friction``, ``limit``, ``contact``: the constraint forces split by row type (joint and tendon
  frictionloss; joint limits, knee stop and tendon limits; foot/torso contacts), ``f_i (J_i v)``.

The run steps the physics one substep at a time in Python (slow); it is a check, not the env's path.
With Euler at 1 ms the balance closes to about 1 mJ over 1-2 s of standing, squatting, a leg
retraction or a passive fall (``tests/sim/test_sim_energy.py``, stated tolerance 0.01 J/s). Under
violent random commands (35-70 J/s of actuator work, as much dissipated) the residual grows with
the throughput, up to 0.14 J in 1 s (0.12 % of sum |W_i|), and halves when the step is halved: it is
the Euler scheme's first-order integration error, not energy created by a spring or contact
(``tests/sim/test_sim_slow.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from eed.actuation import clamp_actuator_velocities

TERMS = ("actuator", "damping", "friction", "limit", "contact")


def _constraint_row_terms(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Term index (into TERMS) of every active constraint row."""
    t = data.efc_type
    out = np.full(t.shape, TERMS.index("contact"))
    out[(t == mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF) | (t == mujoco.mjtConstraint.mjCNSTR_FRICTION_TENDON)] = \
        TERMS.index("friction")
    out[(t == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT) | (t == mujoco.mjtConstraint.mjCNSTR_LIMIT_TENDON)] = \
        TERMS.index("limit")
    other = (t == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
    if np.any(other):
        raise RuntimeError("the replica has no equality constraints; the balance does not book them")
    return out


@dataclass(frozen=True)
class Balance:
    """Result of :func:`work_energy_balance` (all in J)."""

    dE: float
    work: dict
    duration: float

    @property
    def residual(self) -> float:
        """``Delta E - sum of the work terms``: what the balance fails to explain."""
        return self.dE - sum(self.work.values())


def work_energy_balance(env, controls, limp: bool = False) -> Balance:
    """Run ``controls`` ((n, 4) actuator velocity commands, one per 25 ms control step, clamped by
    the one clamp) from the env's current state and book every generalized force's work.
    With ``limp`` the servos are switched off for the run (and on again afterwards)."""
    m, d = env.model, env.data
    controls = np.asarray(controls, dtype=float)
    if controls.ndim != 2 or controls.shape[1] != 4:
        raise ValueError(f"controls must have shape (n, 4), got {controls.shape}")
    was = env.actuated
    env.set_actuation(not limp)
    try:
        mujoco.mj_forward(m, d)
        E0 = float(d.energy.sum())
        work = np.zeros(len(TERMS))
        h = m.opt.timestep
        for u in controls:
            d.ctrl[:] = clamp_actuator_velocities(u, env.frame.theta if env.frame is not None else
                                                  np.zeros(4), env.robot)
            env.window.place(d, env.terrain_heights(), float(d.qpos[0]))
            for _ in range(env.n_substeps):
                v0 = d.qvel.copy()
                mujoco.mj_step(m, d)
                # mj_step = mj_forward at (q_n, v_n), then integration: the forces and constraint
                # Jacobian left in data are those of step n, the velocity is now v_{n+1}.
                vm = 0.5 * (v0 + d.qvel)
                work[0] += h * d.qfrc_actuator @ vm
                work[1] += h * d.qfrc_damper @ vm
                if d.nefc:
                    jv = np.zeros(d.nefc)
                    mujoco.mj_mulJacVec(m, d, jv, vm)
                    np.add.at(work, _constraint_row_terms(m, d), h * d.efc_force * jv)
            mujoco.mj_forward(m, d)
            env.frame = env._frame()
        E1 = float(d.energy.sum())
    finally:
        env.set_actuation(was)
    return Balance(dE=E1 - E0, work=dict(zip(TERMS, work.tolist())), duration=len(controls) * env.robot.dt)
