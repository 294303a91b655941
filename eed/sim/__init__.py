"""The MuJoCo replica of the spring-loaded biped and its 40 Hz environment (Sec. IV-A2, Fig. 3b).

* :mod:`eed.sim.robot`: :class:`ReplicaParams` (every physical number the paper does not give, with
  its reason) and the MJCF generator :func:`replica_mjcf` (Appendix A geometry, Eq. 38 springs);
* :mod:`eed.sim.env`: :class:`WalkerEnv` (``reset``/``step`` -> :class:`eed.observation.SensorFrame`),
  :func:`termination_reason` (Sec. III-D);
* :mod:`eed.sim.terrain`: flat and random-height ground (Sec. V-A3);
* :mod:`eed.sim.balance`: the work-energy balance check;
* :mod:`eed.sim.demo`: stand, then retract a leg (scripted, for viewers and tutorials).
"""

from eed.sim.env import HipState, InitialPose, WalkerEnv, termination_reason
from eed.sim.robot import ReplicaParams, replica_mjcf
from eed.sim.terrain import FLAT, ROUGH_10MM, ROUGH_15MM, TerrainParams

__all__ = ["WalkerEnv", "InitialPose", "HipState", "termination_reason", "ReplicaParams", "replica_mjcf",
           "TerrainParams", "FLAT", "ROUGH_10MM", "ROUGH_15MM"]
