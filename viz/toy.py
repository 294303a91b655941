"""A stand-in producer for the viewer: a small planar two-leg toy in MuJoCo (not the paper's robot)
stepped at the paper's 40 Hz control rate (Sec. IV-A1), with its energy-state computed by
:mod:`eed.energy` (Eq. 18) and the target E* of Eq. (19).

It exists so the viewer, its tests and ``eed bench view`` run before (and independently of) the
MuJoCo replica in ``eed.sim``. Its legs are plain two-link legs with a spring at the knee; the hips and
knees follow a fixed shuffling pattern through position servos. It is *not* a controller.

Deviation (V2): the "prediction" of this toy is a persistence forecast (E stays as it is, std grows as
sqrt(k) * 0.3 J), only to exercise the Fig. 6 plot; the real one is the pMPC rollout (Eq. 1).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from eed.energy import (elastic_energy, gravitational_energy, radial_tangential_energies,
                        signed_tangential_energy, target_energy)
from eed.params import GaitParams, RobotParams
from viz.sources import ViewFrame, energies_dict

_TOY_XML = """
<mujoco model="toy_walker">
  <compiler angle="radian"/>
  <option timestep="0.001" integrator="implicitfast"><flag energy="enable"/></option>
  <default>
    <joint damping="0.3" armature="0.01"/>
    <geom friction="1 0.01 0.001" solref="0.005 1" solimp="0.95 0.99 0.001"/>
    <position kp="120" kv="4"/>
  </default>
  <worldbody>
    <light pos="0 -1 3" dir="0 0.3 -1"/>
    <geom name="floor" type="plane" size="4 0.6 0.1" rgba="0.92 0.92 0.88 1"/>
    <body name="torso" pos="0 0 0.498">
      <joint name="root_x" type="slide" axis="1 0 0" damping="0"/>
      <joint name="root_z" type="slide" axis="0 0 1" damping="0"/>
      <!-- toy only: a pitch spring keeps the torso upright (nothing balances it) -->
      <joint name="root_pitch" type="hinge" axis="0 1 0" stiffness="300" damping="8"/>
      <geom name="torso" type="box" size="0.11 0.09 0.05" mass="10.65" rgba="0.25 0.45 0.8 1"/>
{legs}    </body>
  </worldbody>
  <actuator>
    <position name="hip_L" joint="hip_L" ctrlrange="-1.2 1.2"/>
    <position name="knee_L" joint="knee_L" ctrlrange="0 1.8"/>
    <position name="hip_R" joint="hip_R" ctrlrange="-1.2 1.2"/>
    <position name="knee_R" joint="knee_R" ctrlrange="0 1.8"/>
  </actuator>
</mujoco>
"""
_LEG_XML = """
      <body name="thigh_{side}" pos="0 {y} 0">
        <joint name="hip_{side}" type="hinge" axis="0 1 0" range="-1.2 1.2"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.25" size="0.016" mass="0.2" rgba="{rgba}"/>
        <body name="shin_{side}" pos="0 0 -0.25">
          <joint name="knee_{side}" type="hinge" axis="0 1 0" range="0 1.8" stiffness="150" springref="0.6"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.25" size="0.012" mass="0.1" rgba="{rgba}"/>
          <geom name="foot_{side}" type="sphere" pos="0 0 -0.25" size="0.02" mass="0.01" rgba="0.2 0.2 0.2 1"/>
        </body>
      </body>
"""
TOY_WALKER_XML = _TOY_XML.replace("{legs}", _LEG_XML.format(side="L", y=0.06, rgba="0.85 0.5 0.2 1")
                                  + _LEG_XML.format(side="R", y=-0.06, rgba="0.3 0.7 0.3 1"))
STAND = np.array([-0.3, 0.6, -0.3, 0.6])  # hip_L, knee_L, hip_R, knee_R: feet under the hips


def toy_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(TOY_WALKER_XML)


class ToyWalker:
    """The toy stepped at 40 Hz (25 x 1 ms); :meth:`frame` reports its Eq. (18) energy-state."""

    def __init__(self, model: mujoco.MjModel | None = None, *, robot: RobotParams = RobotParams(),
                 gait: GaitParams = GaitParams(), horizon: int = 10, shuffle: bool = True,
                 max_distance: float = 3.0) -> None:
        self.model = model or toy_model()
        self.data = mujoco.MjData(self.model)
        self.robot = robot
        self.gait = gait
        self.horizon = horizon
        self.shuffle = shuffle
        self.max_distance = max_distance
        self.trial = -1
        self.dt = robot.dt
        self.substeps = int(round(self.dt / self.model.opt.timestep))
        self.mass = float(self.model.body_subtreemass[1])
        m = self.model
        self._springs = np.flatnonzero(m.jnt_stiffness > 0)
        self._spring_q = m.jnt_qposadr[self._springs]
        self._feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("foot_L", "foot_R")]
        self.samples_s = 0.0
        self.reset()

    def reset(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        for j, q in zip(("hip_L", "knee_L", "hip_R", "knee_R"), STAND):
            d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]] = q
        d.ctrl[:] = STAND
        mujoco.mj_forward(m, d)
        self.x0 = float(d.subtree_com[1, 0])
        self.trial += 1

    def set_speed(self, v_p: float) -> None:
        """A new gait speed v_p changes E* (Eq. 19) from the next frame on."""
        self.gait = self.gait.with_speed(v_p)

    def step(self) -> None:
        d = self.data
        if self.shuffle:
            s = np.sin(2 * np.pi * 1.2 * d.time)
            d.ctrl[:] = STAND + np.array([-0.25 * s, 0.5 * max(s, 0), 0.25 * s, 0.5 * max(-s, 0)])
        mujoco.mj_step(self.model, d, nstep=self.substeps)
        mujoco.mj_forward(self.model, d)  # position-stage quantities for *this* state
        self.samples_s += self.dt
        com = d.subtree_com[1]
        if com[2] < 0.3 or com[0] - self.x0 > self.max_distance:  # fell, or reached the plane's end
            self.reset()

    def foot_forces(self) -> np.ndarray:
        """Normal contact force on (left, right) foot, N."""
        F = np.zeros(2)
        f6 = np.zeros(6)
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            for leg, g in enumerate(self._feet):
                if g in (c.geom1, c.geom2):
                    mujoco.mj_contactForce(self.model, self.data, i, f6)
                    F[leg] += abs(f6[0])
        return F

    def energy_state(self, F_foot: np.ndarray) -> np.ndarray:
        """Eq. (18) for the toy: CoM height and velocity split radially/tangentially about the more
        loaded foot (the support foot), E_S over its knee springs."""
        d = self.data
        com = d.subtree_com[1]
        v_com = _com_velocity(self.model, d)
        foot = d.geom_xpos[self._feet[int(np.argmax(F_foot))]]
        r = np.array([com[0] - foot[0], com[2] - foot[2]])
        L = float(np.hypot(*r))
        radial = r / L
        tangential = np.array([radial[1], -radial[0]])  # forward (+x) when the leg is upright
        v = np.array([v_com[0], v_com[2]])
        P_R_dot, P_T_dot = float(v @ radial), float(v @ tangential)
        E_R, E_T = radial_tangential_energies(P_R_dot, P_T_dot, self.mass)
        theta_s = d.qpos[self._spring_q] - self.model.qpos_spring[self._spring_q]
        E_S = elastic_energy(theta_s, self.model.jnt_stiffness[self._springs])
        E_g = gravitational_energy(com[2], self.mass, self.robot.g)
        return np.array([E_g, E_R, signed_tangential_energy(E_T, P_T_dot), E_S], dtype=float)

    def frame(self) -> ViewFrame:
        F = self.foot_forces()
        E = self.energy_state(F)
        k = np.arange(1, self.horizon + 1)[:, None]
        # Deviation (V2): a persistence forecast stands in for the pMPC rollout (toy only).
        return ViewFrame(
            t=float(self.data.time), energies=energies_dict(E, target_energy(self.robot, self.gait)),
            phase="DS" if np.all(F > 5.0) else "SS", trial=self.trial,
            distance=float(self.data.subtree_com[1, 0] - self.x0), samples_s=self.samples_s,
            qpos=self.data.qpos, pred_mean=np.repeat(E[None], self.horizon, axis=0),
            pred_std=0.3 * np.sqrt(k) * np.ones((1, 4)), pred_dt=self.dt, F_foot=F)


def _com_velocity(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Linear velocity of the subtree CoM of body 1 (mass-weighted body CoM velocities)."""
    v = np.zeros(3)
    vel = np.zeros(6)
    total = 0.0
    for b in range(1, model.nbody):
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, b, vel, 0)
        # object velocity is at the body frame origin; shift to the body CoM: v + w x (xipos - xpos)
        w, lin = vel[:3], vel[3:]
        v += model.body_mass[b] * (lin + np.cross(w, data.xipos[b] - data.xpos[b]))
        total += model.body_mass[b]
    return v / total


class Producer:
    """Steps a walker (anything with ``step()``, ``frame()``, ``dt``) in its own thread at ``rate``
    times real time (0 = as fast as possible), pushing each frame to ``sink`` (e.g.
    ``QueueSource.push``). Records each step's compute time (step + frame + push) in ``step_times``."""

    def __init__(self, walker, sink, *, rate: float = 1.0, max_steps: int | None = None,
                 estop=None) -> None:
        self.walker, self.sink, self.rate, self.max_steps = walker, sink, rate, max_steps
        self.estop = estop
        """A :class:`viz.estop.SimEStop` (or None): while engaged, the walker is not stepped."""
        self.step_times: list[float] = []
        self.late = 0
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="eed-producer", daemon=True)
        self.lock = threading.Lock()

    def start(self) -> "Producer":
        self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        self._thread.join(timeout)

    def _run(self) -> None:
        try:
            next_t = time.perf_counter()
            n = 0
            while not self._stop.is_set() and (self.max_steps is None or n < self.max_steps):
                if self.estop is not None and self.estop.hold(give_up=self._stop.is_set):
                    next_t = time.perf_counter()  # halted: restart the clock, no late steps
                    continue
                t0 = time.perf_counter()
                with self.lock:
                    self.walker.step()
                    frame = self.walker.frame()
                self.sink(frame)
                self.step_times.append(time.perf_counter() - t0)
                n += 1
                if self.rate > 0:
                    next_t += self.walker.dt / self.rate
                    delay = next_t - time.perf_counter()
                    if delay > 0:
                        self._stop.wait(delay)
                    else:
                        self.late += 1
        except BaseException as exc:  # reported by whoever owns the producer
            self.error = exc


@dataclass
class Demo:
    """A viewer fed by the toy: ``app`` (started), ``source``, ``producer`` (started if asked),
    ``walker``; every gait speed set from the GUI is applied to the walker and kept in ``speeds``."""

    app: object
    source: object
    producer: Producer
    walker: ToyWalker
    speeds: list = field(default_factory=list)

    def stop(self) -> None:
        self.producer.stop()
        self.app.stop()


def start_demo(*, host: str = "127.0.0.1", port: int = 0, start_producer: bool = True,
               verbose: bool = False, walker=None, name: str = "demo (toy walker)") -> Demo:
    """Start a :class:`viz.app.ViewerApp` on ``walker`` (default: the toy), its producer pushing
    40 Hz frames (anything with ``step()``, ``frame()``, ``set_speed(v_p)``, ``dt``, ``model``)."""
    from viz.app import ViewerApp
    from viz.sources import QueueSource

    walker = ToyWalker() if walker is None else walker
    from viz.estop import SimEStop

    source = QueueSource(name)
    producer = Producer(walker, source.push, estop=SimEStop())
    demo = Demo(app=None, source=source, producer=producer, walker=walker)

    def on_gait_speed(v_p: float) -> None:
        with producer.lock:
            walker.set_speed(v_p)
        demo.speeds.append(v_p)

    demo.app = ViewerApp(walker.model, source, host=host, port=port, on_gait_speed=on_gait_speed,
                         verbose=verbose, estop=producer.estop).start()
    if start_producer:
        producer.start()
    return demo
