"""CasADi symbolic twin of the kinematic and energy relations (Appendix A; Eq. 3-5, 18, 33-38).

The numeric modules :mod:`eed.kinematics` and :mod:`eed.energy` write the paper's closed forms.
This module derives the same quantities a second, independent way, so tests can compare values and
Jacobians:

* the foot is found from the *linkage points* (hip, lever tip, rod end, knee) with the shin rigid
  to the knee link at ``theta_knee``; the parallelogram is not assumed, so the twin also checks that
  the knee link stays parallel to the lever;
* the inverse of Eq. (34)-(35) is obtained by solving the (affine) map symbolically, and the task
  <-> local velocity maps are its Jacobians;
* leg length and its rate come from ``|foot|`` and the chain rule, not from Eq. (36)-(37);
* the CoM (hip) velocity is the Jacobian of the hip position w.r.t. (theta1, theta2, theta_T) times
  the rates, then projected on the support leg, not the closed-form split of :mod:`eed.kinematics`;
* Eq. (5): ``1^T E = 0.5 J Theta_dot^2 + 0.5 K Theta^2 + C`` is solved with a CasADi root-finder for
  the actuator velocity given energy and position, which shows that position and velocity are
  implicit in one another (tutorial 2).

Functions are built once per :class:`~eed.params.RobotParams` and cached.
"""

from __future__ import annotations

import functools

import casadi as ca

from eed.params import RobotParams

_R = RobotParams()


def _u(t):
    """Link direction ``u(t) = (-cos t, -sin t)`` (conventions in :mod:`eed.params`)."""
    return ca.vertcat(-ca.cos(t), -ca.sin(t))


def _angle_of(v):
    """Inverse of :func:`_u`: the angle t with ``v / |v| = u(t)``."""
    return ca.atan2(-v[1], -v[0])


@functools.lru_cache(maxsize=8)
def kinematics(robot: RobotParams = _R) -> dict[str, ca.Function]:
    """CasADi functions of one leg's kinematics:

    * ``task_from_local(theta1, theta2) -> (phi, psi)``: Eq. (34)-(35);
    * ``local_from_task(phi, psi) -> (theta1, theta2)``: derived by solving Eq. (34)-(35);
    * ``foot(theta1, theta2) -> (x, z)``: from the linkage points, in the torso frame;
    * ``leg_length(theta1, theta2) -> L``: ``|foot|``;
    * ``leg_rate(theta1, theta2, theta1_dot, theta2_dot) -> dL/dt``: chain rule on ``|foot|``;
    * ``local_rates_from_task(phi, psi, phi_dot, psi_dot) -> (theta1_dot, theta2_dot)``: Jacobian;
    * ``foot_jacobian(theta1, theta2) -> d foot / d(theta1, theta2)`` (2 x 2).
    """
    th1, th2 = ca.SX.sym("theta1"), ca.SX.sym("theta2")
    th1d, th2d = ca.SX.sym("theta1_dot"), ca.SX.sym("theta2_dot")
    phi_s, psi_s = ca.SX.sym("phi"), ca.SX.sym("psi")
    phid, psid = ca.SX.sym("phi_dot"), ca.SX.sym("psi_dot")
    theta = ca.vertcat(th1, th2)

    # Eq. (34)-(35), written as an affine map theta -> (phi, psi) = A theta + b.
    phi = 0.5 * (robot.theta_knee - th1 + th2)
    psi = 0.5 * (ca.pi - robot.theta_knee - th1 - th2)
    task = ca.vertcat(phi, psi)
    A = ca.jacobian(task, theta)
    b = ca.substitute(task, theta, ca.DM.zeros(2))
    theta_of_task = ca.solve(A, ca.vertcat(phi_s, psi_s) - b)  # the inverse, derived symbolically

    # The linkage: thigh hip->knee, lever hip->lever tip, rod lever tip->rod end (parallel to thigh),
    # knee link knee->rod end; the shin is rigid to the knee link at theta_knee.
    knee = robot.l_thigh * _u(th1)
    lever_tip = robot.l_lever * _u(th2)
    rod_end = lever_tip + robot.l_rod * _u(th1)
    knee_link_angle = _angle_of(rod_end - knee)
    foot = knee + robot.l_shin * _u(knee_link_angle + robot.theta_knee)
    L = ca.norm_2(foot)
    L_rate = ca.jacobian(L, theta) @ ca.vertcat(th1d, th2d)

    rates_of_task = ca.jacobian(theta_of_task, ca.vertcat(phi_s, psi_s)) @ ca.vertcat(phid, psid)

    return {
        "task_from_local": ca.Function("task_from_local", [th1, th2], [phi, psi]),
        "local_from_task": ca.Function("local_from_task", [phi_s, psi_s],
                                       [theta_of_task[0], theta_of_task[1]]),
        "foot": ca.Function("foot", [th1, th2], [foot]),
        "leg_length": ca.Function("leg_length", [th1, th2], [L]),
        "leg_rate": ca.Function("leg_rate", [th1, th2, th1d, th2d], [L_rate]),
        "local_rates_from_task": ca.Function("local_rates_from_task", [phi_s, psi_s, phid, psid],
                                             [rates_of_task[0], rates_of_task[1]]),
        "foot_jacobian": ca.Function("foot_jacobian", [th1, th2], [ca.jacobian(foot, theta)]),
    }


@functools.lru_cache(maxsize=8)
def support_leg_energy(robot: RobotParams = _R) -> ca.Function:
    """Eq. (18) from first principles for a planted support foot at the origin:

    ``E(theta1, theta2, theta_T, theta1_dot, theta2_dot, theta_T_dot, theta_spr (4)) -> [E_g, E_R, E_T_signed, E_S]``.

    The hip is at ``-R(theta_T) foot_local`` (the foot at the origin), its velocity is the Jacobian
    times the rates, and the radial / tangential parts are projections on the unit vector from the
    foot to the hip and on its forward normal."""
    th = ca.SX.sym("theta", 3)          # theta1, theta2, theta_T
    thd = ca.SX.sym("theta_dot", 3)
    spr = ca.SX.sym("theta_spr", 4)
    foot_local = kinematics(robot)["foot"](th[0], th[1])
    c, s = ca.cos(th[2]), ca.sin(th[2])
    R = ca.vertcat(ca.horzcat(c, s), ca.horzcat(-s, c))   # pitch rotation, sense of Eq. (33)
    hip = -R @ foot_local
    hip_dot = ca.jacobian(hip, th) @ thd
    e_R = hip / ca.norm_2(hip)
    e_T = ca.vertcat(e_R[1], -e_R[0])                      # forward normal of the leg
    v_R, v_T = ca.dot(hip_dot, e_R), ca.dot(hip_dot, e_T)
    E_g = robot.m * robot.g * hip[1]
    E_R = 0.5 * robot.m * v_R**2
    E_T = ca.sign(v_T) * 0.5 * robot.m * v_T**2
    k = ca.DM(list(robot.spring_constants))
    E_S = 0.5 * ca.dot(k * spr, spr)
    return ca.Function("support_leg_energy", [th, thd, spr], [ca.vertcat(E_g, E_R, E_T, E_S)])


@functools.lru_cache(maxsize=8)
def actuator_energy_relation() -> dict[str, ca.Function]:
    """Eq. (4)-(5) for one actuator: ``E = 0.5 J theta_dot^2 + 0.5 K theta^2 + C`` and its implicit
    inverse ``theta_dot(E, theta)`` found by a Newton root-finder (the positive root).

    Returns ``{"energy": (theta, theta_dot, J, K, C) -> E,
    "velocity_from_energy": (E, theta, J, K, C, guess) -> theta_dot}``."""
    th, thd, J, K, C, E = (ca.SX.sym(n) for n in ("theta", "theta_dot", "J", "K", "C", "E"))
    energy = 0.5 * J * thd**2 + 0.5 * K * th**2 + C
    residual = ca.Function("residual", [thd, ca.vertcat(E, th, J, K, C)],
                           [energy - E])
    solver = ca.rootfinder("velocity_from_energy_solver", "newton", residual)
    guess = ca.SX.sym("guess")
    thd_root = solver(guess, ca.vertcat(E, th, J, K, C))
    return {
        "energy": ca.Function("actuator_energy", [th, thd, J, K, C], [energy]),
        "velocity_from_energy": ca.Function("velocity_from_energy", [E, th, J, K, C, guess], [thd_root]),
    }
