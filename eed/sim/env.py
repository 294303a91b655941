"""The replica as an environment: 40 Hz steps of actuator velocity commands -> sensor frames.

Implements Sec. IV-A (velocity-controlled actuators at 40 Hz, limited to +-6 rad/s; Table I sensors),
Eq. (38) (``theta = theta^act + theta^spr``: the frame carries both readings) and the termination
conditions of Sec. III-D (target distance, fall ``P_z <= 0.35 m``, falling back
``P_x_dot <= -0.75 m/s``) in :func:`termination_reason`.

One control step: the command goes through :func:`eed.actuation.clamp_actuator_velocities` (the one
clamp; NaN/inf raise :class:`eed.actuation.CommandError`), becomes the ``ctrl`` of four ``intvelocity``
servos, MuJoCo advances ``n_substeps`` (25) physics steps of 1 ms in one ``mj_step`` call, then
``mj_forward`` makes positions, sensors and energies describe the state *after* the step (they
describe the state before the last substep otherwise), and the frame is assembled by numpy indexing.

Ground truth in ``SensorFrame.extras`` (for cross-checks and viewers, never for the learner):

``E_potential``, ``E_kinetic``
    MuJoCo's own energies (gravity + the four springs; kinetic including rotor armature), J.
``hip_pos``, ``hip_vel``
    true world (x, z) of the hip and its velocity, m and m/s (Table I: CoM ~ hip).
``foot_pos``
    (2, 2) world (x, z) of the foot-ball centres, left then right, m.
``P_z_true``
    hip height above the centre of the foot with the larger ground force (the lower foot if neither
    touches), m: the support leg's ``L cos psi^w`` of Table I, measured.
``distance``
    hip x travelled since the reset, m.
``qpos``, ``qvel``
    copies of MuJoCo's state (11,), for replay in a viewer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from eed.actuation import CommandError, clamp_actuator_velocities
from eed.kinematics import foot_position_world, local_from_task
from eed.observation import LEG_NAMES, SensorFrame
from eed.params import DEG, RobotParams, TerminationParams
from eed.sim.latency import CommandLatency
from eed.sim.robot import ReplicaParams, replica_mjcf
from eed.sim.terrain import FLAT, TerrainParams, TerrainWindow, ball_centre_height, sample_heights, terrain_mjcf

__all__ = ["InitialPose", "HipState", "WalkerEnv", "termination_reason", "CommandError"]


@dataclass(frozen=True)
class InitialPose:
    """Pose the robot is placed in before it settles: task angles per leg (left, right), torso pitch.

    Default: double support with phi = 14 deg on both legs, the left (rear, support) leg at
    ``psi^w = +14 deg`` (foot behind the hip) and the right (front) leg at ``psi^w = -14 deg``:
    the DS requirements of Sec. IV-C1 with theta_stride = 28 deg."""

    # Deviation (R5): the paper gives no start pose; this is the DS requirement pose, left leg rear.
    phi: tuple[float, float] = (14.0 * DEG, 14.0 * DEG)
    psi_w: tuple[float, float] = (14.0 * DEG, -14.0 * DEG)
    theta_T: float = 0.0
    hip_x: float = 0.0

    def joint_angles(self, robot: RobotParams = RobotParams()) -> np.ndarray:
        """(theta1 L, theta2 L, theta1 R, theta2 R) of this pose: Eq. (33) ``psi = psi^w - theta_T``,
        then the inverse of Eq. (34)-(35)."""
        phi = np.asarray(self.phi, dtype=float)
        psi = np.asarray(self.psi_w, dtype=float) - self.theta_T
        t1, t2 = local_from_task(phi, psi, robot.theta_knee)
        return np.array([t1[0], t2[0], t1[1], t2[1]])


@dataclass(frozen=True)
class HipState:
    """True hip (~CoM, Table I) position and velocity in the world, m and m/s."""

    x: float
    z: float
    x_dot: float
    z_dot: float


def termination_reason(distance: float, P_z: float, P_x_dot: float,
                       params: TerminationParams = TerminationParams()) -> str | None:
    """Sec. III-D: ``"fall"`` if ``P_z <= 0.35 m``, ``"back"`` if ``P_x_dot <= -0.75 m/s``,
    ``"target"`` if the distance reaches the target (20 m), else ``None`` (checked in that order)."""
    if not all(math.isfinite(v) for v in (distance, P_z, P_x_dot)):
        raise ValueError(f"termination needs finite values, got {distance!r}, {P_z!r}, {P_x_dot!r}")
    if P_z <= params.P_z_fall:
        return "fall"
    if P_x_dot <= params.P_x_dot_back:
        return "back"
    if distance >= params.target_distance:
        return "target"
    return None


@dataclass
class _Index:
    """Addresses inside mjModel/mjData, resolved once by name."""

    act_q: np.ndarray = field(default_factory=lambda: np.zeros(4, int))      # rotor qpos (4,)
    act_v: np.ndarray = field(default_factory=lambda: np.zeros(4, int))      # rotor dof (4,)
    spr_q: np.ndarray = field(default_factory=lambda: np.zeros(2, int))      # thigh spring qpos L, R
    spr_v: np.ndarray = field(default_factory=lambda: np.zeros(2, int))
    knee_q: np.ndarray = field(default_factory=lambda: np.zeros(2, int))
    knee_v: np.ndarray = field(default_factory=lambda: np.zeros(2, int))
    lever_tendon: np.ndarray = field(default_factory=lambda: np.zeros(2, int))
    foot_site: np.ndarray = field(default_factory=lambda: np.zeros(2, int))
    foot_sensor: np.ndarray = field(default_factory=lambda: np.zeros((2, 3), int))
    hip_site: int = 0


def _resolve(model: mujoco.MjModel) -> _Index:
    def jq(name):
        return int(model.jnt_qposadr[model.joint(name).id])

    def jv(name):
        return int(model.jnt_dofadr[model.joint(name).id])

    ix = _Index()
    act_names = [f"theta{j}_act_{leg}" for leg in LEG_NAMES for j in (1, 2)]
    ix.act_q = np.array([jq(n) for n in act_names])
    ix.act_v = np.array([jv(n) for n in act_names])
    ix.spr_q = np.array([jq(f"theta1_spr_{leg}") for leg in LEG_NAMES])
    ix.spr_v = np.array([jv(f"theta1_spr_{leg}") for leg in LEG_NAMES])
    ix.knee_q = np.array([jq(f"knee_{leg}") for leg in LEG_NAMES])
    ix.knee_v = np.array([jv(f"knee_{leg}") for leg in LEG_NAMES])
    ix.lever_tendon = np.array([model.tendon(f"lever_spring_{leg}").id for leg in LEG_NAMES])
    ix.foot_site = np.array([model.site(f"foot_{leg}").id for leg in LEG_NAMES])
    ix.foot_sensor = np.array([int(model.sensor_adr[model.sensor(f"F_foot_{leg}").id]) + np.arange(1, 4)
                               for leg in LEG_NAMES])
    ix.hip_site = model.site("hip").id
    actuator_order = [model.actuator(f"theta{j}_{leg}").id for leg in LEG_NAMES for j in (1, 2)]
    if actuator_order != [0, 1, 2, 3]:
        raise RuntimeError(f"actuators out of joint order: {actuator_order}")
    return ix


class WalkerEnv:
    """The MuJoCo replica as a 40 Hz environment.

    ``reset(seed, initial_pose=None, initial_speed=0.0) -> SensorFrame`` and
    ``step(u_act) -> SensorFrame`` with ``u_act`` the four actuator velocity commands (rad/s) in
    joint order (theta1 L, theta2 L, theta1 R, theta2 R). Deterministic for a seed (the seed draws
    the terrain heights; nothing else is random).

    ``limp=True`` switches the servos off from the start, so the reset's settling already collapses
    the robot; to watch a fall from standing, reset and then call ``set_actuation(False)``."""

    ROOT_X, ROOT_Z, ROOT_PITCH = 0, 1, 2

    def __init__(self, robot: RobotParams = RobotParams(), replica: ReplicaParams = ReplicaParams(),
                 terrain: TerrainParams = FLAT, termination: TerminationParams = TerminationParams(),
                 limp: bool = False):
        self.robot, self.replica, self.terrain, self.termination_params = robot, replica, terrain, termination
        self.xml = replica_mjcf(robot, replica, terrain_mjcf(terrain))
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.ix = _resolve(self.model)
        self.window = TerrainWindow(self.model, terrain)
        self.n_substeps = replica.n_substeps(robot)
        self.latency = CommandLatency(replica.latency_substeps(), self.n_substeps)
        """The commands in flight (``ReplicaParams.command_latency``)."""
        self._gain = self.model.actuator_gainprm.copy()
        self._bias = self.model.actuator_biasprm.copy()
        self._heights = np.zeros(terrain.n_tiles)
        self._t0 = 0.0
        self._x0 = 0.0
        self._theta = np.zeros(4)
        self._lever_offset = robot.theta_knee if replica.linkage == "massless" else 0.0
        self.frame: SensorFrame | None = None
        self.set_actuation(not limp)

    # --- actuation ---------------------------------------------------------------------------------

    def set_actuation(self, on: bool) -> None:
        """Servos on (default) or off ("limp": zero servo gains, the rotors move freely)."""
        self.model.actuator_gainprm[:] = self._gain if on else 0.0
        self.model.actuator_biasprm[:] = self._bias if on else 0.0
        self.actuated = bool(on)

    # --- reset ---------------------------------------------------------------------------------------

    def terrain_heights(self) -> np.ndarray:
        """Tile top heights of the current terrain (for tests and viewers; the walker never sees them)."""
        return self._heights.copy()

    def set_terrain_heights(self, heights) -> None:
        """Set the course's tile top heights (m, each in ``[0, h_max]``), effective at once
        (``reset`` draws them from its seed and calls this)."""
        h = np.asarray(heights, dtype=float)
        if h.shape != (self.terrain.n_tiles,):
            raise ValueError(f"expected {self.terrain.n_tiles} tile heights, got shape {h.shape}")
        if np.any(~np.isfinite(h)) or np.any(h < 0.0) or np.any(h > self.terrain.h_max):
            raise ValueError(f"tile heights must lie in [0, {self.terrain.h_max}] m")
        self._heights = h.copy()
        self.window.place(self.data, self._heights, float(self.data.qpos[self.ROOT_X]), force=True)

    def _pose_qpos(self, pose: InitialPose) -> np.ndarray:
        """qpos for ``pose`` with zero spring deflection and the feet ``clearance`` above the ground."""
        m, r = self.robot, self.replica
        theta = pose.joint_angles(m)
        qpos = self.model.qpos0.copy()
        qpos[self.ROOT_X] = pose.hip_x
        qpos[self.ROOT_PITCH] = pose.theta_T
        qpos[self.ix.act_q] = theta
        qpos[self.ix.spr_q] = 0.0
        phi = np.asarray(pose.phi, dtype=float)
        if np.any(phi < m.phi_stop) or np.any(phi > r.phi_max_stop):
            raise ValueError(f"initial phi must lie in [{m.phi_stop}, {r.phi_max_stop}] rad, got {phi}")
        qpos[self.ix.knee_q] = 2.0 * phi                     # q_knee = theta2 + theta_knee - theta1 = 2 phi
        if r.linkage == "explicit":                          # rod parallel to the thigh: theta1 - theta2
            for leg, name in enumerate(LEG_NAMES):
                qpos[self.model.jnt_qposadr[self.model.joint(f"rod_{name}").id]] = theta[2 * leg] - theta[2 * leg + 1]
        feet = foot_position_world((pose.hip_x, 0.0), theta[[0, 2]], theta[[1, 3]], pose.theta_T, m)
        rest = ball_centre_height(self.terrain, self._heights, feet[:, 0], r.foot_radius)
        qpos[self.ROOT_Z] = float(np.max(rest + r.clearance - feet[:, 1]))
        return qpos

    def _initial_velocity(self, speed: float) -> None:
        """Hip moving forward at ``speed`` with both feet at rest: solve the spring and knee rates of
        each leg from its foot Jacobian; rotors start at rest."""
        # Deviation (R5): the paper does not say how a trial starts moving; the walking notes' batches
        # used initial forward speeds 0-0.8 m/s. This gives the speed with both feet planted.
        m, d = self.model, self.data
        d.qvel[:] = 0.0
        d.qvel[self.ROOT_X] = speed
        mujoco.mj_forward(m, d)
        jacp = np.zeros((3, m.nv))
        for leg in range(2):
            mujoco.mj_jacSite(m, d, jacp, None, int(self.ix.foot_site[leg]))
            cols = [int(self.ix.spr_v[leg]), int(self.ix.knee_v[leg])]
            A = jacp[[0, 2]][:, cols]
            b = -jacp[[0, 2], self.ROOT_X] * speed
            d.qvel[cols] = np.linalg.solve(A, b)

    def reset(self, seed: int = 0, initial_pose: InitialPose | None = None,
              initial_speed: float = 0.0) -> SensorFrame:
        """Draw the terrain from ``seed``, place the robot in ``initial_pose`` (default: double support,
        see :class:`InitialPose`) with its feet 1 mm above the ground, let it settle for
        ``settle_time`` (0.5 s) with zero commands, then give the hip ``initial_speed`` (m/s, forward,
        feet at rest). Returns the first frame (t = 0)."""
        if not math.isfinite(initial_speed):
            raise ValueError(f"initial_speed must be finite, got {initial_speed!r}")
        if initial_speed != 0.0 and self.replica.linkage != "massless":
            raise ValueError("initial_speed is implemented for the massless linkage only")
        m, d = self.model, self.data
        pose = InitialPose() if initial_pose is None else initial_pose
        mujoco.mj_resetData(m, d)
        self.set_terrain_heights(sample_heights(self.terrain, seed))
        d.qpos[:] = self._pose_qpos(pose)
        self.window.place(d, self._heights, pose.hip_x, force=True)
        d.act[:] = d.qpos[self.ix.act_q]          # intvelocity setpoints = current rotor angles
        d.ctrl[:] = 0.0
        mujoco.mj_forward(m, d)
        n_settle = int(round(self.replica.settle_time / self.replica.timestep))
        if n_settle:
            mujoco.mj_step(m, d, nstep=n_settle)
        if initial_speed != 0.0:
            self._initial_velocity(initial_speed)
        mujoco.mj_forward(m, d)
        self._t0 = float(d.time)
        self._x0 = float(d.site_xpos[self.ix.hip_site, 0])
        self.latency.reset()
        self.frame = self._frame()
        return self.frame

    # --- step ----------------------------------------------------------------------------------------

    def step(self, u_act) -> SensorFrame:
        """Apply four actuator velocity commands (rad/s) for one control period (25 ms).

        The command is clamped by :func:`eed.actuation.clamp_actuator_velocities` (the one clamp:
        +-6 rad/s, not further beyond a joint limit) given the current joint angles; NaN or infinite
        commands raise :class:`CommandError`. With a command latency d
        (``ReplicaParams.command_latency``) the commands issued before act for the first d ms
        (:class:`eed.sim.latency.CommandLatency`)."""
        if self.frame is None:
            raise RuntimeError("call reset() before step()")
        u = clamp_actuator_velocities(u_act, self._theta, self.robot)
        m, d = self.model, self.data
        self.window.place(d, self._heights, float(d.qpos[self.ROOT_X]))
        # Deviation: R11 -- a command latency: the commands in flight act first
        for n, acting in self.latency.segments(u):
            d.ctrl[:] = acting
            mujoco.mj_step(m, d, nstep=n)
        mujoco.mj_forward(m, d)
        if not np.all(np.isfinite(d.qpos)):
            raise FloatingPointError("the simulation diverged (non-finite qpos)")
        self.frame = self._frame()
        return self.frame

    # --- observation ---------------------------------------------------------------------------------

    def _frame(self) -> SensorFrame:
        d, ix = self.data, self.ix
        qpos, qvel = d.qpos, d.qvel
        theta_act = qpos[ix.act_q]
        theta_spr = np.empty(4)
        theta_spr[0::2] = qpos[ix.spr_q]
        theta_spr[1::2] = d.ten_length[ix.lever_tendon]
        theta_spr[1::2] -= self._lever_offset            # Eq. (38): tendon = theta2^spr + theta_knee
        theta_spr_dot = np.empty(4)
        theta_spr_dot[0::2] = qvel[ix.spr_v]
        theta_spr_dot[1::2] = d.ten_velocity[ix.lever_tendon]
        force = d.sensordata[ix.foot_sensor]             # (2, 3) net contact force per foot
        F = np.sqrt((force * force).sum(axis=1))
        self._theta = theta_act + theta_spr
        hip = d.site_xpos[ix.hip_site, ::2].copy()
        feet = d.site_xpos[ix.foot_site][:, ::2]
        extras = {
            "E_potential": float(d.energy[0]),
            "E_kinetic": float(d.energy[1]),
            "hip_pos": hip,
            "hip_vel": qvel[:2].copy(),                  # root_x, root_z: the hip site is on the root
            "foot_pos": feet,
            "P_z_true": float(hip[1] - feet[int(np.argmax(F)) if F.max() > 0.0 else int(np.argmin(feet[:, 1])), 1]),
            "distance": float(hip[0] - self._x0),
            "qpos": qpos.copy(),
            "qvel": qvel.copy(),
        }
        return SensorFrame(
            t=float(d.time - self._t0), theta_act=theta_act, theta_spr=theta_spr,
            theta_act_dot=qvel[ix.act_v], theta_spr_dot=theta_spr_dot,
            theta_T=float(qpos[self.ROOT_PITCH]), theta_T_dot=float(qvel[self.ROOT_PITCH]),
            F_foot=F, extras=extras)

    def observe(self) -> SensorFrame:
        """``mj_forward`` and the frame of the current MuJoCo state (e.g. after editing ``data.qpos``)."""
        self.window.place(self.data, self._heights, float(self.data.qpos[self.ROOT_X]))
        mujoco.mj_forward(self.model, self.data)
        self.frame = self._frame()
        return self.frame

    # --- ground truth helpers --------------------------------------------------------------------------

    def hip_state(self) -> HipState:
        """True hip position and velocity (the hip site is on the root, so its velocity is the root's)."""
        d = self.data
        hip = d.site_xpos[self.ix.hip_site]
        return HipState(float(hip[0]), float(hip[2]), float(d.qvel[self.ROOT_X]), float(d.qvel[self.ROOT_Z]))

    @property
    def distance(self) -> float:
        """Hip x travelled since the reset, m."""
        return float(self.data.site_xpos[self.ix.hip_site, 0] - self._x0)

    def termination(self, frame: SensorFrame | None = None, P_z: float | None = None,
                    P_x_dot: float | None = None) -> str | None:
        """Sec. III-D conditions via :func:`termination_reason`. ``P_z`` and ``P_x_dot`` default to the
        ground truth (``P_z_true``, hip x velocity); pass the support-leg estimates
        of :mod:`eed.states` to terminate exactly as the paper's robot does."""
        f = self.frame if frame is None else frame
        if f is None:
            raise RuntimeError("call reset() first")
        # Deviation (R6): without support-leg estimates, ground truth stands in for P_z and P_x_dot.
        Pz = f.extras["P_z_true"] if P_z is None else P_z
        Pxd = float(f.extras["hip_vel"][0]) if P_x_dot is None else P_x_dot
        return termination_reason(f.extras["distance"], Pz, Pxd, self.termination_params)

    @property
    def time(self) -> float:
        """Time since the reset's settling ended, s."""
        return float(self.data.time - self._t0)
