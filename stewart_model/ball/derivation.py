"""Symbolic derivation of the ball's rolling dynamics on a moving plate (CasADi).

This is the derivation behind :func:`stewart.ball.exact.exact_rhs`, kept apart so
that the closed form there is checked against equations that a machine assembled and
solved, not against a second copy of the same hand algebra.

Model (Newton-Euler in the plate frame, with the fictitious forces):

* plate frame ``P``: rotation ``R = Rz(gamma) Ry(beta) Rx(alpha)`` (eq. 3) from the pose
  angles, origin ``t`` (the pose's translation); ``omega`` is the plate's angular velocity
  in ``P`` components, found here from ``[omega]x = R^T dR/dt`` by differentiating ``R``
  (no hand-written Euler-rate matrix), ``omega_dot`` its time derivative, ``a_o = R^T t''``
  the origin's acceleration;
* ball: centre ``rho = [x_b, y_b, h]`` in ``P`` (``h`` = ball centre above the plate frame
  origin), angular velocity ``Omega`` (inertial, ``P`` components), inertia ``k m r^2``;
* rolling without slipping: the ball's contact point moves with the plate, which gives
  ``rho' = r (Omega - omega) x e_z``, i.e. ``Omega_x = omega_x - y_b'/r`` and
  ``Omega_y = omega_y + x_b'/r``; ``Omega_z`` (the spin about the plate normal,
  ``omega_n``) is free and is the fifth state;
* unknowns ``[x_b'', y_b'', Omega_x', Omega_y', Omega_z', F_x, F_y, F_z]`` (``F`` = contact
  force on the ball, ``P`` components): three Newton equations
  ``m (rho'' + a_o + omega' x rho + omega x (omega x rho) + 2 omega x rho') = F + m R^T g``,
  three Euler equations ``k m r^2 (Omega' + omega x Omega) = (-r e_z) x F`` and the two
  time-differentiated rolling constraints; CasADi solves this 8 x 8 linear system
  symbolically.
"""

from __future__ import annotations

from functools import cache

import casadi as ca

#: Order of the ``ball`` parameter vector of :func:`exact_function`.
BALL_PARAMETER_ORDER = ("radius", "height", "mass", "inertia_factor", "gravity")


def rotation_sx(alpha: ca.SX, beta: ca.SX, gamma: ca.SX) -> ca.SX:
    """``Rz(gamma) Ry(beta) Rx(alpha)`` (eq. 3) as a 3 x 3 CasADi expression."""
    ca_, sa = ca.cos(alpha), ca.sin(alpha)
    cb, sb = ca.cos(beta), ca.sin(beta)
    cg, sg = ca.cos(gamma), ca.sin(gamma)
    rx = ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, ca_, -sa), ca.horzcat(0, sa, ca_))
    ry = ca.vertcat(ca.horzcat(cb, 0, sb), ca.horzcat(0, 1, 0), ca.horzcat(-sb, 0, cb))
    rz = ca.vertcat(ca.horzcat(cg, -sg, 0), ca.horzcat(sg, cg, 0), ca.horzcat(0, 0, 1))
    return rz @ ry @ rx


def _time_derivative(expr: ca.SX, variables: ca.SX, rates: ca.SX) -> ca.SX:
    """Chain rule: ``d expr / dt = (d expr / d variables) rates``."""
    return ca.jtimes(expr, variables, rates)


def plate_kinematics_sx(pose: ca.SX, pose_dot: ca.SX, pose_ddot: ca.SX
                        ) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """Rotation, angular velocity and acceleration (plate frame) and origin acceleration.

    Returns:
        ``(R (3, 3), omega (3,), omega_dot (3,), a_o (3,))``, the last three in plate
        frame components.
    """
    angles, rates, accels = pose[3:6], pose_dot[3:6], pose_ddot[3:6]
    rot = rotation_sx(angles[0], angles[1], angles[2])
    rot_dot = ca.reshape(_time_derivative(ca.reshape(rot, 9, 1), angles, rates), 3, 3)
    skew = rot.T @ rot_dot
    omega = ca.vertcat(skew[2, 1], skew[0, 2], skew[1, 0])
    both = ca.vertcat(angles, rates)
    omega_dot = _time_derivative(omega, both, ca.vertcat(rates, accels))
    accel_origin = rot.T @ pose_ddot[0:3]
    return rot, omega, omega_dot, accel_origin


def newton_euler_solution(state: ca.SX, pose: ca.SX, pose_dot: ca.SX, pose_ddot: ca.SX,
                          ball: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Solve the rolling ball's Newton-Euler equations for the state derivative.

    Args:
        state: ``[x_b, x_b', y_b, y_b', omega_n]`` (5,).
        pose, pose_dot, pose_ddot: plate pose and its derivatives (6,) each.
        ball: ``[radius, height, mass, inertia_factor, gravity]`` (5,).

    Returns:
        ``(state_dot (5,), force (3,))``: the contact force on the ball in plate frame
        components (``force[2]`` is the normal force).
    """
    x, xd, y, yd, wn = (state[i] for i in range(5))
    r, h, m, k, g = (ball[i] for i in range(5))
    rot, w, wd, a_o = plate_kinematics_sx(pose, pose_dot, pose_ddot)
    e_z = ca.DM([0, 0, 1])
    rho = ca.vertcat(x, y, h)
    rho_dot = ca.vertcat(xd, yd, 0)
    spin = ca.vertcat(w[0] - yd / r, w[1] + xd / r, wn)   # rolling: Omega_x, Omega_y
    gravity_plate = rot.T @ ca.vertcat(0, 0, -g)

    unknowns = ca.SX.sym("u", 8)   # [x'', y'', Omega'(3), F(3)]
    rho_ddot = ca.vertcat(unknowns[0], unknowns[1], 0)
    spin_dot, force = unknowns[2:5], unknowns[5:8]
    accel = (rho_ddot + a_o + ca.cross(wd, rho) + ca.cross(w, ca.cross(w, rho))
             + 2 * ca.cross(w, rho_dot))
    newton = m * accel - force - m * gravity_plate
    euler = k * m * r**2 * (spin_dot + ca.cross(w, spin)) - ca.cross(-r * e_z, force)
    # d/dt of rho' = r (Omega - omega) x e_z, x and y rows (the z row is 0 = 0).
    rolling = rho_ddot - r * ca.cross(spin_dot - wd, e_z)
    # Rows scaled to accelerations (Newton / m, Euler / (m r)) for a well-conditioned solve.
    residual = ca.vertcat(newton / m, euler / (m * r), rolling[0:2])
    jac = ca.jacobian(residual, unknowns)
    rhs = -ca.substitute(residual, unknowns, ca.DM.zeros(8))
    solution = ca.solve(jac, rhs)
    state_dot = ca.vertcat(xd, solution[0], yd, solution[1], solution[4])
    return state_dot, solution[5:8]


@cache
def exact_function() -> ca.Function:
    """CasADi function ``(state, pose, pose_dot, pose_ddot, ball) -> (state_dot, force)``.

    Shapes: state (5,), pose/pose_dot/pose_ddot (6,), ball (5,) in the order of
    :data:`BALL_PARAMETER_ORDER`; outputs state_dot (5,) and the contact force on the ball
    (3,) in plate frame components [N].
    """
    state = ca.SX.sym("state", 5)
    pose, pose_dot, pose_ddot = (ca.SX.sym(n, 6) for n in ("pose", "pose_dot", "pose_ddot"))
    ball = ca.SX.sym("ball", 5)
    state_dot, force = newton_euler_solution(state, pose, pose_dot, pose_ddot, ball)
    return ca.Function("ball_exact", [state, pose, pose_dot, pose_ddot, ball],
                       [state_dot, force], ["state", "pose", "pose_dot", "pose_ddot", "ball"],
                       ["state_dot", "force"])


#: The terms of eq. 14 (and a few it lacks) whose coefficients
#: :func:`eq14_coefficients` reports: a name is a product of factors separated by spaces,
#: ``v^2`` a square.
EQ14_TERMS = {
    "x_b''": ("beta", "beta_ddot", "beta_dot^2 x_b", "alpha_dot beta_dot y_b",
              "alpha_dot^2 x_b", "alpha_ddot", "x_b"),
    "y_b''": ("alpha", "alpha_ddot", "alpha_dot^2 y_b", "alpha_dot beta_dot x_b",
              "beta_dot^2 y_b", "beta_ddot", "y_b"),
}


_REDUCED_VARIABLES = ("x_b", "x_b_dot", "y_b", "y_b_dot", "alpha", "beta", "alpha_dot",
                      "beta_dot", "alpha_ddot", "beta_ddot")


@cache
def _reduced_function() -> ca.Function:
    """The exact model under assumptions 3-4 (no translation, gamma = 0), spin 0."""
    names = _REDUCED_VARIABLES
    sym = {n: ca.SX.sym(n) for n in names}
    ball = ca.SX.sym("ball", 5)
    zero = ca.SX(0)
    state = ca.vertcat(sym["x_b"], sym["x_b_dot"], sym["y_b"], sym["y_b_dot"], zero)
    pose = ca.vertcat(zero, zero, zero, sym["alpha"], sym["beta"], zero)
    pose_dot = ca.vertcat(zero, zero, zero, sym["alpha_dot"], sym["beta_dot"], zero)
    pose_ddot = ca.vertcat(zero, zero, zero, sym["alpha_ddot"], sym["beta_ddot"], zero)
    state_dot, _ = exact_function()(state, pose, pose_dot, pose_ddot, ball)
    variables = ca.vertcat(*(sym[n] for n in names))
    acc = state_dot[[1, 3]]
    jac = ca.jacobian(acc, variables)
    hess = [ca.hessian(acc[i], variables)[0] for i in range(2)]
    return ca.Function("eq14_reduced", [variables, ball], [acc, jac, *hess])


def eq14_coefficients(radius: float, height: float, inertia_factor: float = 0.4,
                      gravity: float = 9.81) -> dict[str, dict[str, float]]:
    """Leading-order coefficients of the exact model under the thesis's assumptions 3-4.

    The exact accelerations (no plate translation, ``gamma = 0``, spin 0) are expanded
    about the level plate at rest, every variable 0: a linear term's coefficient is a
    first derivative there; a term ``a b p`` (two rates times a position) is read as the
    mixed second derivative in ``a`` and ``b`` at ``p = 1``, and ``a^2 p`` as half the
    second derivative in ``a`` at ``p = 1`` (the accelerations are affine in ``p``).

    Returns:
        ``{"x_b''": {term: coefficient}, "y_b''": {...}}`` with the terms of
        :data:`EQ14_TERMS`, in the units of the accelerations per unit of the factors.
    """
    names = _REDUCED_VARIABLES
    index = {n: i for i, n in enumerate(names)}
    ball = [radius, height, 1.0, inertia_factor, gravity]
    f = _reduced_function()
    out: dict[str, dict[str, float]] = {}
    for row, (acc_name, terms) in enumerate(EQ14_TERMS.items()):
        out[acc_name] = {}
        for term in terms:
            parts = term.split()
            point = [0.0] * len(names)
            if len(parts) == 1 and "^" not in term:            # linear term
                jac = f(point, ball)[1].full()
                out[acc_name][term] = float(jac[row, index[term]])
                continue
            position = parts[-1]
            point[index[position]] = 1.0
            hess = f(point, ball)[2 + row].full()
            if "^2" in parts[0]:
                rate = parts[0].split("^")[0]
                coeff = 0.5 * hess[index[rate], index[rate]]
            else:
                coeff = hess[index[parts[0]], index[parts[1]]]
            out[acc_name][term] = float(coeff)
    return out
