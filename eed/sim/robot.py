"""The MuJoCo replica of the spring-loaded biped: Fig. 3(b), Sec. IV-A2, Appendix A Eq. (33)-(38).

Implements the robot of Fig. 3 with the paper's geometry (:class:`eed.params.RobotParams`) and, in
:class:`ReplicaParams`, every physical number the paper does not give (masses of the links, rotor
armature, spring damping, joint friction, servo gains, torque limit, contact model, integrator),
each with the reason for its value.

Structure (generated as MJCF text by :func:`replica_mjcf`; radians throughout):

* planar root: ``root_x`` (slide +x), ``root_z`` (slide +z), ``root_pitch`` (hinge about +y), so
  ``qpos[root_pitch] = theta_T`` and ``theta_T > 0`` pitches the front of the torso down;
* per leg (``left``, ``right``), all hinges about -y so that their angles increase back -> down ->
  forward, the sense of theta1, theta2 (a link at angle t points along ``u(t) = (-cos t, -sin t)``):

  - ``theta1_act_<leg>``: thigh actuator rotor (armature, servo), on the torso at the hip;
  - ``theta1_spr_<leg>``: thigh spring (150 N m/rad), in series with the rotor, carrying the thigh, so
    ``theta1 = theta1_act + theta1_spr`` (Eq. 38) is the thigh's angle in the torso frame;
  - ``knee_<leg>``: the knee, angle ``q_knee = shin angle - theta1``;
  - ``theta2_act_<leg>``: lever actuator rotor (armature, servo), on the torso at the hip.

* the parallel lever-rod linkage (Appendix A): lever, rod, knee link and hip form a parallelogram,
  so the knee link stays parallel to the lever and the shin points along ``theta2 + theta_knee``.
  The replica uses the *massless-linkage* variant of ``../shared/design/mujoco-model.md``: the lever
  and rod carry no mass, so the lever angle is the kinematic function
  ``theta2 = theta1 + q_knee - theta_knee`` and the lever spring is a fixed tendon
  ``lever_spring_<leg> = theta1_act + theta1_spr + q_knee - theta2_act`` with stiffness 150 N m/rad
  and rest length ``theta_knee``, i.e. ``theta2^spr = tendon length - theta_knee`` (Eq. 38). A
  second fixed tendon ``theta2_<leg> = theta1_act + theta1_spr + q_knee`` carries the hardware limit
  on theta2. Consequences, exact by construction (checked in ``tests/sim``):
  ``q_knee = theta2 + theta_knee - theta1 = 2 phi`` (Eq. 34), the foot is at
  ``l_thigh u(theta1) + l_shin u(theta2 + theta_knee)`` and ``L = (l_thigh + l_shin) cos phi``
  (Eq. 36). The knee stop ``phi >= phi_stop`` is the lower limit of the knee joint.
  # Deviation (R1): the lever and rod are massless (their mass is counted in m_thigh). Against the
  # explicit variant (``ReplicaParams(linkage="explicit")``: 1 g lever and rod bodies, connect
  # equality) the replica differs by <= 0.40 mm and 0.09 deg over 0.5 s of a leg retraction
  # (tests/sim/test_sim_linkage.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from eed.params import DEG, GaitParams, RobotParams, param
from eed.observation import LEG_NAMES


def spring_damping_for_ratio(zeta: float, robot: RobotParams = RobotParams(),
                             gait: GaitParams = GaitParams()) -> float:
    """Joint damping c (N m s/rad, on each of the two leg springs) that gives the support leg's
    radial spring mode the damping ratio ``zeta`` at the stance length (phi = phi_min = 14 deg).

    The two springs act in task space as ``k_phi = k_thigh + k_lever`` (theta1_dot = -phi_dot - psi_dot,
    theta2_dot = phi_dot - psi_dot with the other task angle held), and Eq. (36) gives
    ``dL/dphi = -l_leg sin phi = -a``, so the radial stiffness and damping are
    ``k_r = 2 k / a^2``, ``c_r = 2 c / a^2``; with the torso mass m on this leg
    ``zeta = c_r / (2 sqrt(k_r m))``, i.e. ``c = zeta a sqrt(2 k m)`` (k = k_thigh = k_lever)."""
    if not (math.isfinite(zeta) and zeta >= 0.0):
        raise ValueError(f"damping ratio must be finite and >= 0, got {zeta!r}")
    a = robot.l_leg * math.sin(gait.phi_min)
    k = 0.5 * (robot.k_thigh + robot.k_lever)
    return zeta * a * math.sqrt(2.0 * k * robot.m)


def leg_mode_damping_ratio(c: float, robot: RobotParams = RobotParams()) -> float:
    """Inverse of :func:`spring_damping_for_ratio`: damping ratio of the stance leg's radial mode."""
    return c / spring_damping_for_ratio(1.0, robot)


SPRING_DAMPING_RATIO = 0.2
"""Damping ratio of the support leg's radial spring mode that the default spring damping gives.

The paper gives no value ("friction and damping in all joints to mimic the real robot", Sec. IV-A2).
0.2 is chosen as a moderate ratio for a geared series-elastic leg (viscous gear and bearing loss plus
spring hysteresis), before and independently of any walking result. It is *not* tuned for walking.
The scratch prototype of ``walking-notes.md`` walked only in a band of damping ratios (about
0.2-0.4) with its scripted controller, and at 10 N m s/rad Euler at 1 ms diverges. The default (1.41 N m s/rad) sits at that transition: any walking
result on this replica must be reported together with this value, and ablations over it.
Measured on the replica (``tests/sim/test_sim_env.py``): the standing double-support bounce is a
6.9 Hz mode with damping ratio 0.26 (Coulomb friction off; knee and rotor damping add to the
springs'); with 0.3 N m s/rad it is ~0.08."""


@dataclass(frozen=True)
class ReplicaParams:
    """Physical parameters of the MuJoCo replica that the paper does not give (Sec. IV-A2)."""

    # Deviation (R2): every field below is a replica parameter the paper does not give (Sec. IV-A2
    # says only "friction and damping in all joints"); the reason for each value is its source.
    # --- masses ---------------------------------------------------------------------------------
    m_thigh: float = param(
        0.20, "m_thigh", "kg",
        "chosen here: 'lightweight legs' (Sec. IV-A1); a 0.25 m aluminium/CFRP link with bearings; "
        "the motors sit in the torso (coaxial at the hip), so the leg carries links only")
    m_shin: float = param(
        0.15, "m_shin", "kg", "chosen here: shin link plus rubber foot, lighter than the thigh")
    m_rotor: float = param(
        0.001, "m_rotor", "kg",
        "chosen here: placeholder mass of a rotor body (its inertia is the armature); subtracted "
        "from the torso so the total stays m")
    I_torso: float = param(
        0.10, "I_T,yy", "kg m^2",
        "chosen here: a 0.30 m x 0.15 m box of ~10.5 kg (m (a^2 + c^2) / 12 = 0.098)")
    torso_com_z: float = param(
        0.0, "-", "m",
        "chosen here: torso CoM at the hip, as Table I approximates the CoM with the hip joint")
    # --- actuators ------------------------------------------------------------------------------
    armature: float = param(
        0.01, "J_act", "kg m^2",
        "chosen here: reflected rotor inertia of a geared motor (~3e-6 kg m^2 rotor x ~60^2 gear ratio)")
    servo_kp: float = param(
        800.0, "k_p", "N m/rad",
        "chosen here: intvelocity position gain of the 40 Hz velocity servo (mujoco-model.md: holds "
        "a pose without drift; kp 400 broke the prototype's walking)")
    servo_kv: float = param(
        5.0, "k_v", "N m s/rad",
        "chosen here: servo damping, 0.9 of critical for the armature (2 sqrt(kp J) = 5.7)")
    torque_limit: float = param(
        40.0, "tau_max", "N m",
        "chosen here: about 3x the per-joint torque of a 2 m g stance at phi = 14 deg (~13 N m) and "
        "above the ~17 N m per joint of m g at phi = 37 deg")
    rotor_damping: float = param(
        0.05, "d_act", "N m s/rad", "chosen here: viscous gear loss of the actuator")
    rotor_frictionloss: float = param(
        0.2, "f_act", "N m", "chosen here: Coulomb gear friction, ~0.5% of the torque limit")
    # --- springs and passive joints -------------------------------------------------------------
    # Deviation (R3): spring damping, first-class: zeta = 0.2 of the stance leg's radial mode.
    spring_damping: float = param(
        round(spring_damping_for_ratio(SPRING_DAMPING_RATIO), 3), "d_spr", "N m s/rad",
        "chosen here: gives the stance leg's radial mode (6.8 Hz at phi = 14 deg) a damping ratio "
        "of 0.2 (SPRING_DAMPING_RATIO, spring_damping_for_ratio); first-class, see walking-notes.md")
    spring_frictionloss: float = param(
        0.05, "f_spr", "N m", "chosen here: Coulomb friction of a spring's bearing")
    knee_damping: float = param(
        0.05, "d_knee", "N m s/rad", "chosen here: viscous loss of the knee and linkage bearings")
    knee_frictionloss: float = param(
        0.05, "f_knee", "N m", "chosen here: Coulomb friction of the knee and linkage bearings")
    phi_max_stop: float = param(
        78.5 * DEG, "phi_max", "rad",
        "derived: the largest phi the hardware joint limits allow, "
        "0.5 (theta_knee - theta1_min + theta2_max); upper knee stop")
    limit_solref: tuple[float, float] = param(
        (0.002, 1.0), "-", "(s, -)",
        "chosen here: stiff, critically damped joint/tendon limits (timeconst = 2 dt); MuJoCo's "
        "default 0.02 s lets theta1 pass its limit under ~30 N m (mujoco-model.md, pitfall 4)")
    limit_solimp: tuple[float, float, float] = param(
        (0.95, 0.99, 0.001), "-", "-", "chosen here: as the foot contact")
    # --- feet and contact -----------------------------------------------------------------------
    foot_radius: float = param(0.02, "r_foot", "m", "chosen here: 4 cm rubber ball foot (Fig. 3a)")
    foot_friction: float = param(
        1.0, "mu", "-", "chosen here: rubber on floor; 0.6 broke the prototype's walking")
    foot_solref: tuple[float, float] = param(
        (0.005, 1.0), "-", "(s, -)",
        "chosen here: 0.5 mm static penetration at m g (default solref: 2 mm static, 6 mm peak)")
    foot_solimp: tuple[float, float, float] = param(
        (0.95, 0.99, 0.001), "-", "-", "chosen here: with foot_solref, mujoco-model.md")
    # --- linkage variant ------------------------------------------------------------------------
    linkage: str = param(
        "massless", "-", "-",
        "chosen here: 'massless' (lever spring as a fixed tendon; fastest, exact Appendix A geometry) "
        "for all use; 'explicit' (lever and rod bodies closed by a connect equality) only to validate "
        "it: it needs timestep 5e-5 s and linkage_solref (1e-4, 1), it diverges at 1 ms")
    m_linkage_link: float = param(
        0.001, "m_lever, m_rod", "kg", "chosen here: 1 g lever and rod links of the explicit variant")
    linkage_solref: tuple[float, float] = param(
        (0.002, 1.0), "-", "(s, -)", "chosen here: stiff loop closure (mujoco-model.md: ~2 dt)")
    linkage_solimp: tuple[float, float, float] = param(
        (0.9999, 0.9999, 0.0001), "-", "-", "chosen here: stiff loop closure (mujoco-model.md)")
    # --- numerics -------------------------------------------------------------------------------
    timestep: float = param(
        0.001, "h", "s",
        "chosen here: Euler at 1 ms is within 1 mm of a 0.1 ms reference on a 3 cm drop and closes "
        "the work-energy balance (mujoco-model.md); 25 substeps per 25 ms control step")
    integrator: str = param(
        "Euler", "-", "-", "chosen here: see timestep; implicitfast/discrete were less accurate")
    command_latency: float = param(
        0.0, "d", "ms",
        "chosen here: the time from the frame a command is computed from to the command acting on the "
        "servos; the previous command acts for the first d ms of each period (d >= one period: the "
        "commands queue). 0 is the idealised loop, each command acting at the start of its frame's "
        "period; the paper's ahead scheme applies a command one period (25 ms) after its frame "
        "(Sec. III-D). At substep resolution (a multiple of the timestep)")
    settle_time: float = param(
        0.5, "-", "s", "chosen here: the robot settles on the ground before the first step "
        "(walking-notes: posed 1 mm above ground both feet read 0 N at t = 0)")
    clearance: float = param(
        0.001, "-", "m", "chosen here: feet start this far above the ground before settling")
    hip_width: float = param(
        0.12, "-", "m", "chosen here: lateral leg spacing; visual only, the model is planar")
    torso_size: tuple[float, float, float] = param(
        (0.15, 0.10, 0.075), "-", "m", "chosen here: half sizes of the torso box; visual and "
        "collision with the ground only (a fallen torso rests on the floor)")

    def __post_init__(self) -> None:
        for name in ("m_thigh", "m_shin", "m_rotor", "I_torso", "armature", "servo_kp", "timestep",
                     "foot_radius", "torque_limit"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"ReplicaParams.{name} must be finite and > 0, got {v!r}")
        for name in ("servo_kv", "rotor_damping", "rotor_frictionloss", "spring_damping",
                     "spring_frictionloss", "knee_damping", "knee_frictionloss", "settle_time",
                     "clearance", "foot_friction"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"ReplicaParams.{name} must be finite and >= 0, got {v!r}")
        if not (math.isfinite(self.command_latency) and self.command_latency >= 0.0):
            raise ValueError(f"ReplicaParams.command_latency must be finite and >= 0 ms, got {self.command_latency!r}")
        steps = self.command_latency * 1e-3 / self.timestep
        if abs(steps - round(steps)) > 1e-6:
            raise ValueError(f"command_latency {self.command_latency} ms is not a multiple of the "
                             f"{self.timestep * 1e3:g} ms timestep")
        if self.linkage not in ("massless", "explicit"):
            raise ValueError(f"linkage must be 'massless' or 'explicit', got {self.linkage!r}")
        if self.integrator not in ("Euler", "implicitfast", "implicit", "RK4"):
            raise ValueError(f"unknown MuJoCo integrator {self.integrator!r}")

    def n_substeps(self, robot: RobotParams = RobotParams()) -> int:
        """Physics steps per control step: ``round(dt / h)`` (25 at 40 Hz and 1 ms)."""
        n = round(robot.dt / self.timestep)
        if abs(n * self.timestep - robot.dt) > 1e-9:
            raise ValueError(f"control period {robot.dt} s is not a multiple of timestep {self.timestep} s")
        return n

    def latency_substeps(self) -> int:
        """The command latency in physics steps: ``round(d / h)``."""
        return round(self.command_latency * 1e-3 / self.timestep)

    def torso_mass(self, robot: RobotParams = RobotParams()) -> float:
        """Torso mass so that the whole model weighs m: ``m - 2 (m_thigh + m_shin + 2 m_rotor)``
        (and the two 1 g links per leg of the explicit linkage)."""
        links = 2.0 * self.m_linkage_link if self.linkage == "explicit" else 0.0
        mt = robot.m - 2.0 * (self.m_thigh + self.m_shin + 2.0 * self.m_rotor + links)
        if mt <= 0.0:
            raise ValueError("the legs are heavier than the whole robot")
        return mt


def _v(values) -> str:
    return " ".join(f"{float(x):.10g}" for x in values)


def _leg_mjcf(leg: str, y: float, robot: RobotParams, rep: ReplicaParams) -> str:
    """Bodies of one leg, hanging off the torso at the hip (origin of the torso frame)."""
    lt, ls = robot.l_thigh, robot.l_shin
    knee_lo, knee_hi = 2.0 * robot.phi_stop, 2.0 * rep.phi_max_stop
    rI = rep.m_rotor * 1e-3
    # knee link, rigid with the shin at theta_knee: in the shin frame (shin along local angle 0) it
    # points along local angle -theta_knee, i.e. along theta2 in the torso frame (parallelogram)
    rx, rz = -robot.l_knee * math.cos(robot.theta_knee), robot.l_knee * math.sin(robot.theta_knee)
    inertia_rod = lambda m, l: (m * l * l / 12.0)  # noqa: E731  thin rod about its centre
    return f"""
    <body name="thigh_rotor_{leg}" pos="0 {y:.6g} 0">
      <joint name="theta1_act_{leg}" class="rotor"/>
      <inertial pos="0 0 0" mass="{rep.m_rotor}" diaginertia="{rI} {rI} {rI}"/>
      <body name="thigh_{leg}">
        <joint name="theta1_spr_{leg}" class="spring" stiffness="{robot.k_thigh}"/>
        <inertial pos="{-lt / 2} 0 0" mass="{rep.m_thigh}"
                  diaginertia="1e-5 {inertia_rod(rep.m_thigh, lt):.6g} {inertia_rod(rep.m_thigh, lt):.6g}"/>
        <geom name="thigh_{leg}" class="link" fromto="0 0 0 {-lt} 0 0"/>
        <body name="shin_{leg}" pos="{-lt} 0 0">
          <joint name="knee_{leg}" class="knee" range="{knee_lo:.10g} {knee_hi:.10g}"/>
          <inertial pos="{-ls / 2} 0 0" mass="{rep.m_shin}"
                    diaginertia="1e-5 {inertia_rod(rep.m_shin, ls):.6g} {inertia_rod(rep.m_shin, ls):.6g}"/>
          <geom name="shin_{leg}" class="link" fromto="0 0 0 {-ls} 0 0"/>
          <geom name="foot_{leg}" class="foot" pos="{-ls} 0 0"/>
          <site name="foot_{leg}" pos="{-ls} 0 0"/>
          <site name="knee_{leg}" pos="0 0 0"/>
          <geom name="knee_link_{leg}" class="link" fromto="0 0 0 {rx:.10g} 0 {rz:.10g}" size="0.008"/>
          <site name="rod_end_{leg}" pos="{rx:.10g} 0 {rz:.10g}"/>
        </body>
      </body>
    </body>
    <body name="lever_rotor_{leg}" pos="0 {y:.6g} 0">
      <joint name="theta2_act_{leg}" class="rotor"/>
      <inertial pos="0 0 0" mass="{rep.m_rotor}" diaginertia="{rI} {rI} {rI}"/>
      {_explicit_lever(leg, robot, rep) if rep.linkage == "explicit" else
       f'<geom name="lever_rotor_{leg}" class="link" fromto="0 0 0 {-robot.l_lever} 0 0" size="0.008"/>'}
    </body>"""


def _explicit_lever(leg: str, robot: RobotParams, rep: ReplicaParams) -> str:
    """Explicit variant: lever body on the lever spring hinge, rod body hinged at the lever tip; the
    rod's far end is tied to the knee link's end (``rod_end`` site) by a connect equality."""
    ll, lr, mk = robot.l_lever, robot.l_rod, rep.m_linkage_link
    return f"""<body name="lever_{leg}">
        <joint name="theta2_spr_{leg}" class="spring" stiffness="{robot.k_lever}"/>
        <inertial pos="{-ll / 2} 0 0" mass="{mk}" diaginertia="1e-8 {mk * ll * ll / 12:.6g} {mk * ll * ll / 12:.6g}"/>
        <geom name="lever_{leg}" class="link" fromto="0 0 0 {-ll} 0 0" size="0.008"/>
        <body name="rod_{leg}" pos="{-ll} 0 0">
          <joint name="rod_{leg}" limited="false"/>
          <inertial pos="{-lr / 2} 0 0" mass="{mk}" diaginertia="1e-8 {mk * lr * lr / 12:.6g} {mk * lr * lr / 12:.6g}"/>
          <geom name="rod_{leg}" class="link" fromto="0 0 0 {-lr} 0 0" size="0.006"/>
          <site name="rod_tip_{leg}" pos="{-lr} 0 0"/>
        </body>
      </body>"""


def _leg_tendons(leg: str, robot: RobotParams, rep: ReplicaParams) -> str:
    """Fixed tendons of one leg: theta1 (hardware limit), theta2 (+ theta_knee; hardware limit) and
    the lever spring ``theta2^spr + theta_knee`` (stiffness k_lever, rest length theta_knee)."""
    tk = robot.theta_knee
    if rep.linkage == "explicit":
        # theta2 = theta2_act + theta2_spr directly; "lever_spring" only measures theta2^spr here
        return f"""
    <fixed name="theta1_{leg}" limited="true" range="{robot.theta1_min:.10g} {robot.theta1_max:.10g}">
      <joint joint="theta1_act_{leg}" coef="1"/><joint joint="theta1_spr_{leg}" coef="1"/>
    </fixed>
    <fixed name="theta2_{leg}" limited="true" range="{robot.theta2_min:.10g} {robot.theta2_max:.10g}">
      <joint joint="theta2_act_{leg}" coef="1"/><joint joint="theta2_spr_{leg}" coef="1"/>
    </fixed>
    <fixed name="lever_spring_{leg}"><joint joint="theta2_spr_{leg}" coef="1"/></fixed>"""
    return f"""
    <fixed name="theta1_{leg}" limited="true" range="{robot.theta1_min:.10g} {robot.theta1_max:.10g}">
      <joint joint="theta1_act_{leg}" coef="1"/><joint joint="theta1_spr_{leg}" coef="1"/>
    </fixed>
    <fixed name="theta2_{leg}" limited="true" range="{robot.theta2_min + tk:.10g} {robot.theta2_max + tk:.10g}">
      <joint joint="theta1_act_{leg}" coef="1"/><joint joint="theta1_spr_{leg}" coef="1"/>
      <joint joint="knee_{leg}" coef="1"/>
    </fixed>
    <fixed name="lever_spring_{leg}" stiffness="{robot.k_lever}" springlength="{tk:.10g}"
           damping="{rep.spring_damping}" frictionloss="{rep.spring_frictionloss}">
      <joint joint="theta1_act_{leg}" coef="1"/><joint joint="theta1_spr_{leg}" coef="1"/>
      <joint joint="knee_{leg}" coef="1"/><joint joint="theta2_act_{leg}" coef="-1"/>
    </fixed>"""


def replica_mjcf(robot: RobotParams = RobotParams(), replica: ReplicaParams = ReplicaParams(),
                 terrain_xml: str | None = None) -> str:
    """MJCF text of the replica. ``terrain_xml`` is the ground's ``<geom>`` elements (see
    :mod:`eed.sim.terrain`); the default is a flat plane at z = 0.

    Joint order of every 4-vector: (theta1 left, theta2 left, theta1 right, theta2 right)."""
    rep = replica
    if terrain_xml is None:
        terrain_xml = '<geom name="floor" class="ground" type="plane" size="50 1 0.1" pos="20 0 0"/>'
    lo1, hi1, lo2, hi2 = robot.theta1_min, robot.theta1_max, robot.theta2_min, robot.theta2_max
    sx, sy, sz = rep.torso_size
    mt = rep.torso_mass(robot)
    legs = "".join(_leg_mjcf(leg, y, robot, rep)
                   for leg, y in zip(LEG_NAMES, (0.5 * rep.hip_width, -0.5 * rep.hip_width)))
    tendons = "".join(_leg_tendons(leg, robot, rep) for leg in LEG_NAMES)
    equality = ""
    if rep.linkage == "explicit":
        equality = "\n  <equality>" + "".join(
            f'\n    <connect name="linkage_{leg}" site1="rod_tip_{leg}" site2="rod_end_{leg}" '
            f'solref="{_v(rep.linkage_solref)}" solimp="{_v(rep.linkage_solimp)}"/>'
            for leg in LEG_NAMES) + "\n  </equality>"
    acts = []
    for leg in LEG_NAMES:
        for j, (lo, hi) in (("theta1", (lo1, hi1)), ("theta2", (lo2, hi2))):
            # Deviation (R7): the servo's integrated setpoint is bounded to the joint range (actrange),
            # the servo-side counterpart of eed.actuation's rule "no driving beyond a joint limit".
            acts.append(
                f'<intvelocity name="{j}_{leg}" joint="{j}_act_{leg}" kp="{rep.servo_kp}" '
                f'kv="{rep.servo_kv}" ctrlrange="{-robot.u_max} {robot.u_max}" '
                f'actrange="{lo:.10g} {hi:.10g}" forcerange="{-rep.torque_limit} {rep.torque_limit}"/>')
    sensors = "\n    ".join(
        f'<contact name="F_foot_{leg}" geom1="foot_{leg}" data="found force" reduce="netforce"/>'
        for leg in LEG_NAMES)
    return f"""<mujoco model="eed_spring_loaded_biped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{rep.timestep}" integrator="{rep.integrator}" gravity="0 0 {-robot.g}">
    <flag energy="enable"/>
  </option>
  <visual><global offwidth="960" offheight="540"/></visual>
  <default>
    <joint type="hinge" axis="0 -1 0" solreflimit="{_v(rep.limit_solref)}" solimplimit="{_v(rep.limit_solimp)}"/>
    <tendon solreflimit="{_v(rep.limit_solref)}" solimplimit="{_v(rep.limit_solimp)}"/>
    <geom contype="0" conaffinity="0" density="0"/>
    <default class="rotor">
      <joint armature="{rep.armature}" damping="{rep.rotor_damping}" frictionloss="{rep.rotor_frictionloss}"/>
    </default>
    <default class="spring">
      <joint damping="{rep.spring_damping}" frictionloss="{rep.spring_frictionloss}" springref="0"/>
    </default>
    <default class="knee">
      <joint damping="{rep.knee_damping}" frictionloss="{rep.knee_frictionloss}" limited="true"/>
    </default>
    <default class="link"><geom type="capsule" size="0.012" rgba="0.55 0.6 0.7 1"/></default>
    <default class="foot">
      <geom type="sphere" size="{rep.foot_radius}" contype="1" conaffinity="0" condim="3"
            friction="{rep.foot_friction} 0.005 0.0001" solref="{_v(rep.foot_solref)}"
            solimp="{_v(rep.foot_solimp)}" rgba="0.15 0.15 0.15 1"/>
    </default>
    <default class="ground">
      <geom contype="0" conaffinity="3" condim="3" friction="{rep.foot_friction} 0.005 0.0001"
            solref="{_v(rep.foot_solref)}" solimp="{_v(rep.foot_solimp)}" rgba="0.75 0.72 0.65 1"/>
    </default>
  </default>
  <worldbody>
    <light pos="0 -2 3" dir="0 0.5 -1" directional="true"/>
    {terrain_xml}
    <body name="torso" pos="0 0 0">
      <joint name="root_x" type="slide" axis="1 0 0"/>
      <joint name="root_z" type="slide" axis="0 0 1"/>
      <joint name="root_pitch" type="hinge" axis="0 1 0"/>
      <inertial pos="0 0 {rep.torso_com_z}" mass="{mt:.10g}" diaginertia="{rep.I_torso} {rep.I_torso} {rep.I_torso}"/>
      <geom name="torso" type="box" size="{sx} {sy} {sz}" pos="0 0 {sz}" contype="2" conaffinity="0"
            condim="3" rgba="0.8 0.45 0.2 1"/>
      <site name="hip" pos="0 0 0"/>
      <site name="imu" pos="0 0 {sz}"/>{legs}
    </body>
  </worldbody>
  <tendon>{tendons}
  </tendon>{equality}
  <actuator>
    {chr(10).join('    ' + a for a in acts).lstrip()}
  </actuator>
  <sensor>
    {sensors}
  </sensor>
</mujoco>
"""
