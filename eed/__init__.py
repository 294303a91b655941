"""eed: Energy-exchange Dynamics model-based RL for a spring-loaded biped (Kuo et al., RA-L 2023).

The package follows the data flow of the method:

    sensors (eed.sim / hardware)  ->  eed.observation.SensorFrame
      -> eed.kinematics, eed.energy  ->  eed.states (energy state, Eq. 16-18)
      -> eed.model (LGM-FF, moment matching, Eq. 1)
      -> eed.planner (expected losses, pMPC, Eq. 2)   <- eed.gait (references, control space)
      -> eed.gait.controller (task-space -> actuator velocities) -> eed.actuation (the one clamp)
    eed.learning ties it together into the MBRL loop of Fig. 4.
"""

__version__ = "0.1.0"
