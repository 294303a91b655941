"""The massless-linkage replica against an explicit lever-rod linkage (deviation R1).

The explicit variant has lever and rod bodies (1 g each) and closes the parallelogram with a connect
equality; it needs a 0.05 ms step and a 0.1 ms loop-closure time constant to be stable (at 1 ms it
diverges: a 1 g lever on a 150 N m/rad spring rings at ~3 kHz). Both variants run the same scripted
retraction of the front leg at the same fine step, so the difference is the linkage model only.
Measured: <= 0.40 mm and 0.09 deg over the first 0.5 s; afterwards the robot tips over and the
impacts of the fall amplify any difference (58 mm by 0.6 s), so the comparison stops at 0.5 s."""

import mujoco
import numpy as np
import pytest

from eed import kinematics as K
from eed.observation import RIGHT
from eed.sim.demo import retraction_command
from eed.sim.env import WalkerEnv
from eed.sim.robot import ReplicaParams

FINE = 0.00005
EXPLICIT = ReplicaParams(linkage="explicit", timestep=FINE, linkage_solref=(2 * FINE, 1.0))


def _run(rep, n=20):
    env = WalkerEnv(replica=rep)
    frames = [env.reset(0)]
    u = np.zeros((n, 4))
    u[:4] = retraction_command(RIGHT, 6.0)
    frames += [env.step(v) for v in u]
    return env, frames


@pytest.fixture(scope="module")
def runs():
    return _run(ReplicaParams(timestep=FINE)), _run(EXPLICIT)


def test_explicit_variant_structure():
    m = WalkerEnv(replica=EXPLICIT).model
    assert (m.nv, m.neq) == (15, 2)
    assert m.body_mass.sum() == pytest.approx(11.25, abs=1e-9)
    with pytest.raises(ValueError, match="linkage"):
        ReplicaParams(linkage="rigid")


def test_massless_linkage_matches_the_explicit_linkage(runs):
    (_, fm), (env_e, fe) = runs
    pos = [np.max(np.abs(np.concatenate([a.extras["hip_pos"] - b.extras["hip_pos"],
                                         (a.extras["foot_pos"] - b.extras["foot_pos"]).ravel()])))
           for a, b in zip(fm, fe)]
    ang = [np.max(np.abs(np.append(a.theta - b.theta, a.theta_T - b.theta_T))) for a, b in zip(fm, fe)]
    assert max(pos) < 1e-3
    assert np.degrees(max(ang)) < 0.2
    lift = max(f.extras["foot_pos"][RIGHT][1] for f in fm) - fm[0].extras["foot_pos"][RIGHT][1]
    assert lift > 0.05                                    # the front foot really was lifted


def test_explicit_linkage_closes_and_obeys_appendix_A(runs):
    """Loop closure violation and the Appendix A foot from the measured angles, sub-millimetre."""
    _, (env, frames) = runs
    m, d = env.model, env.data
    for leg in ("left", "right"):
        gap = d.site_xpos[m.site(f"rod_tip_{leg}").id] - d.site_xpos[m.site(f"rod_end_{leg}").id]
        assert np.linalg.norm(gap) < 1e-4
    for f in frames:
        th = f.theta
        foot = K.foot_position_world(f.extras["hip_pos"], th[[0, 2]], th[[1, 3]], f.theta_T)
        assert np.max(np.abs(foot - f.extras["foot_pos"])) < 1e-3
    assert mujoco.mjtConstraint.mjCNSTR_EQUALITY in set(d.efc_type.tolist())
