"""Constrained forward dynamics of the whole mechanism and the ball, in one Pinocchio model.

Constraints, solved together by Pinocchio's ``constraintDynamics`` (proximal KKT):

* the six loop closures: the ``PointAnchorConstraintModel`` of the URDF's ``<loop>``
  elements, converted to ``RigidConstraintModel`` (CONTACT_3D), with Baumgarte
  stabilisation;
* the ball on the plate's top surface, **rolling without slipping**. Rolling is a velocity
  constraint at a moving contact point, so its acceleration form is not that of two fixed
  material points: with ``W = w_ball - w_plate`` and ``n`` the plate normal, the material
  contact points must have the relative acceleration ``-r W x (W x n)``. Pinocchio's
  legacy ``constraintDynamics`` ignores a contact's desired acceleration (checked: setting
  it changes nothing), so the contact is solved on top of the loops by a Schur complement:
  the accelerations are affine in the contact force, three extra solves with unit forces
  give its 3x3 system (:meth:`PlatformDynamics.accelerations`). The normal row also gets a
  Baumgarte term on the ball's height above the surface, the tangential rows one on the
  slip velocity.

The normal contact force is returned with every evaluation: the simulator releases the
contact when it would have to pull (lift-off, reported), and re-attaches the ball with an
inelastic impact when it touches down.

Gravity is ``-g`` along the world's vertical; the base may stand tilted (``base_tilt``), so
in the base frame gravity is ``R_tilt^T [0, 0, -g]``.

One concept, kept whole (about 400 lines): the small list-arithmetic functions are the inner
loop's plain-float 3-vector algebra (cheaper than numpy on three numbers) and serve only it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from stewart import geometry as geo
from stewart.exceptions import InputError, plain
from stewart.model import StewartModel

#: Standard gravity [m/s^2].
GRAVITY = 9.81


@dataclass(frozen=True)
class DynamicsSettings:
    """Settings of the constrained dynamics.

    Attributes:
        base_tilt: orientation of the base in the world, ``(tilt_x, tilt_y)`` [rad], the
            base rotated by ``Ry(tilt_y) Rx(tilt_x)``: the platform standing on a surface
            that is not level (the thesis's main unmeasured disturbance).
        gravity: magnitude of gravity [m/s^2].
        loop_stiffness: Baumgarte natural frequency of the loop-closure correction
            [rad/s] (``Kp = w^2``, ``Kd = 2 w``).
        contact_stiffness: Baumgarte natural frequency of the ball-height correction.
        armature: include the servos' reflected inertia (``[servo_model].armature``).
    """

    base_tilt: tuple[float, float] = (0.0, 0.0)
    gravity: float = GRAVITY
    loop_stiffness: float = 200.0
    contact_stiffness: float = 200.0
    armature: bool = True

    def __post_init__(self) -> None:
        if len(self.base_tilt) != 2 or not all(abs(t) < 0.5 for t in self.base_tilt):
            raise InputError(f"base_tilt = {plain(self.base_tilt)}: allowed two angles in "
                             "(-0.5, 0.5) rad")
        if not 0.0 <= self.gravity <= 100.0:
            raise InputError(f"gravity = {plain(self.gravity)}: allowed [0, 100] m/s^2")
        for name in ("loop_stiffness", "contact_stiffness"):
            if not 0.0 <= getattr(self, name) <= 1e5:
                raise InputError(f"{name} = {plain(getattr(self, name))}: allowed [0, 1e5] rad/s")


@dataclass(frozen=True)
class ContactForce:
    """The plate's force on the ball at the contact, in plate axes [N].

    Attributes:
        normal: along the plate normal; positive pushes the ball away from the plate.
        tangential: in the plate plane (x, y), the friction that rolling needs, (2,).
    """

    normal: float
    tangential: np.ndarray

    @property
    def friction_ratio(self) -> float:
        """|tangential| / normal: the friction coefficient rolling needs (inf if lifting)."""
        return float(np.linalg.norm(self.tangential) / self.normal) if self.normal > 0 \
            else float("inf")


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (numpy's ``cross`` costs ~15 us of overhead)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _cross3(a: list[float], b: list[float]) -> list[float]:
    """Cross product of two 3-vectors given as lists of floats."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _mv(m: list[list[float]], x: list[float]) -> list[float]:
    """3x3 matrix (nested lists) times a 3-vector (list)."""
    return [m[0][0] * x[0] + m[0][1] * x[1] + m[0][2] * x[2],
            m[1][0] * x[0] + m[1][1] * x[1] + m[1][2] * x[2],
            m[2][0] * x[0] + m[2][1] * x[1] + m[2][2] * x[2]]


def _dot(a: list[float], b: list[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _add(a: list[float], b: list[float]) -> list[float]:
    return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]


def _solve3(m: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``m^-1 b`` for a 3x3 ``m`` by Cramer's rule (``np.linalg.solve`` costs ~10 us)."""
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = m.tolist()
    r0, r1, r2 = b.tolist()
    m0, m1, m2 = b1 * c2 - b2 * c1, b2 * c0 - b0 * c2, b0 * c1 - b1 * c0
    det = a0 * m0 + a1 * m1 + a2 * m2
    return np.array([
        (r0 * m0 + a1 * (b2 * r2 - r1 * c2) + a2 * (r1 * c1 - b1 * r2)),
        (a0 * (r1 * c2 - b2 * r2) + r0 * m1 + a2 * (b0 * r2 - r1 * c0)),
        (a0 * (b1 * r2 - r1 * c1) + a1 * (r1 * c0 - b0 * r2) + r0 * m2)]) / det


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """A contiguous index array as a slice (cheaper to index with)."""
    index = np.asarray(index)
    if index.size and np.all(np.diff(index) == 1):
        return slice(int(index[0]), int(index[-1]) + 1)
    return index


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _placement(q7: np.ndarray) -> pin.SE3:
    """SE3 of a free-flyer configuration (x, y, z, qx, qy, qz, qw)."""
    return pin.XYZQUATToSE3(q7)


@dataclass(frozen=True)
class _Body:
    """Kinematics of a free body (a free-flyer joint of the model), world quantities."""

    rotation: np.ndarray
    origin: np.ndarray
    omega: np.ndarray
    velocity: np.ndarray
    omega_local: np.ndarray
    velocity_local: np.ndarray

    @classmethod
    def of(cls, q7: np.ndarray, v6: np.ndarray) -> _Body:
        placement = _placement(q7)
        rot = placement.rotation
        return cls(rot, placement.translation.copy(), rot @ v6[3:], rot @ v6[:3],
                   v6[3:].copy(), v6[:3].copy())

    def velocity_terms(self, s_world: np.ndarray) -> np.ndarray:
        """The part of a material point's acceleration that does not depend on ``a``."""
        return (self.rotation @ _cross(self.omega_local, self.velocity_local)
                + _cross(self.omega, _cross(self.omega, s_world)))

    def point_map(self, s_world: np.ndarray) -> np.ndarray:
        """The material point's map ``[R, -[s]x R]``, (3, 6).

        It takes the local twist ``[v_l, w_l]`` to the world velocity of the point at offset
        ``s_world`` (and ``a6`` to the part of its acceleration linear in ``a6``).
        """
        return np.hstack([self.rotation, -_skew(s_world) @ self.rotation])

    def point_velocity(self, s_world: np.ndarray) -> np.ndarray:
        return self.velocity + _cross(self.omega, s_world)

    def point_acceleration(self, a6: np.ndarray, s_world: np.ndarray,
                           linear: bool = False) -> np.ndarray:
        """World classical acceleration of the material point at offset ``s_world``.

        ``a6`` is the free-flyer's acceleration (local linear, local angular). With
        ``linear``, only the part linear in ``a6`` (no velocity terms).
        """
        rot = self.rotation
        alpha = rot @ a6[3:]
        if linear:
            return rot @ a6[:3] + _cross(alpha, s_world)
        origin_acc = rot @ (a6[:3] + _cross(self.omega_local, self.velocity_local))
        return (origin_acc + _cross(alpha, s_world)
                + _cross(self.omega, _cross(self.omega, s_world)))


def base_gravity(settings: DynamicsSettings) -> np.ndarray:
    """Gravity in the base frame [m/s^2], (3,)."""
    tx, ty = settings.base_tilt
    rot_base_in_world = geo.rotation_matrix(tx, ty, 0.0)
    return rot_base_in_world.T @ np.array([0.0, 0.0, -settings.gravity])


class PlatformDynamics:
    """Forward dynamics of one :class:`StewartModel` under its loops and the ball's rolling.

    Holds its own copies of the Pinocchio model (with armature and gravity set) and data.
    """

    def __init__(self, stewart: StewartModel, settings: DynamicsSettings | None = None
                 ) -> None:
        self.stewart = stewart
        self.settings = s = settings or DynamicsSettings()
        self.params = p = stewart.params
        model = pin.Model(stewart.model)
        armature = np.zeros(model.nv)
        if s.armature:
            armature[stewart.index.servo_v] = p.servo_model.armature
        model.armature = armature
        model.gravity = pin.Motion(base_gravity(s), np.zeros(3))
        self.model = model
        self.armature = armature
        self.idx = stewart.index
        self.ball_joint = model.getJointId("ball_free")
        self.plate_joint = model.getJointId("plate_free")

        def loops() -> list[pin.RigidConstraintModel]:
            out = []
            for cm in stewart.constraint_models:
                rcm = pin.convertToRigidConstraintModel(model, cm, pin.ReferenceFrame.LOCAL)
                rcm.m_baumgarte_parameters.Kp = s.loop_stiffness**2
                rcm.m_baumgarte_parameters.Kd = 2.0 * s.loop_stiffness
                out.append(rcm)
            return out

        self._loops = pin.StdVec_RigidConstraintModel(loops())
        self._loop_datas = pin.StdVec_RigidConstraintData([c.createData() for c in self._loops])
        # (Its elements once: iterating the std::vector wrapper costs ~7 us.)
        self._loop_data_list = list(self._loop_datas)
        self._data = model.createData()
        pin.initConstraintDynamics(model, self._data, self._loops, self._loop_datas)
        self._kin_data = model.createData()
        self.prox = pin.ProximalSettings(1e-12, 1e-12, 0.0, 10)
        self._surface = p.plate_surface_height
        self._radius = p.ball_radius
        self._ball_mass = p.ball_mass
        self._ball_inertia = 0.4 * p.ball_mass * p.ball_radius**2
        iq, iv = stewart.index.plate_q, stewart.index.plate_v
        self._plate_qv = (iq, iv)
        self._ball_qv = (stewart.index.ball_q, stewart.index.ball_v)
        self._kp = s.contact_stiffness**2
        self._kd = 2.0 * s.contact_stiffness
        #: Evaluations between updates of the contact response (1: every evaluation,
        #: exact; more: faster, the response matrix is a function of q only).
        self.contact_refresh = 1
        self._response: np.ndarray | None = None
        self._rel_gain = np.eye(3)
        self._steps_since_refresh = 0
        self._slices = (_as_slice(self._ball_qv[0]), _as_slice(self._plate_qv[0]))
        self._jac = np.zeros((3, model.nv))
        self._twist_slices = tuple(_as_slice(i) for i in (
            self._ball_qv[1][:3], self._ball_qv[1][3:], self._plate_qv[1][:3],
            self._plate_qv[1][3:]))
        self._n_loop_rows = sum(c.residualSize() for c in self._loops)
        self._rhs = np.zeros((self._n_loop_rows + model.nv, 3))

    # ------------------------------------------------------------------ geometry
    def ball_in_plate(self, q: np.ndarray) -> np.ndarray:
        """Ball centre in the plate frame [m], (3,)."""
        placement_plate = _placement(q[self._plate_qv[0]])
        return placement_plate.actInv(q[self._ball_qv[0][:3]])

    def ball_gap(self, q: np.ndarray) -> float:
        """Distance from the ball's surface to the plate's top surface [m] (< 0: overlap)."""
        return float(self.ball_in_plate(q)[2] - self._surface - self._radius)

    def _bodies(self, q: np.ndarray, v: np.ndarray) -> tuple[_Body, _Body]:
        return (_Body.of(q[self._plate_qv[0]], v[self._plate_qv[1]]),
                _Body.of(q[self._ball_qv[0]], v[self._ball_qv[1]]))

    # ------------------------------------------------------------------ dynamics
    def last_loop_residual(self) -> float:
        """Largest loop-closure residual [m] at the configuration last evaluated."""
        return float(np.max(np.abs(np.concatenate(
            [d.contact_placement_error.linear for d in self._loop_data_list]))))

    def accelerations(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, contact: bool,
                      force: bool = True) -> tuple[np.ndarray, ContactForce | None]:
        """Joint accelerations (nv,) and the contact force (None without contact).

        The loops are solved by Pinocchio's ``constraintDynamics``; the rolling contact by
        a Schur complement on top: the accelerations are affine in the contact force
        ``f`` (on the ball, ``-f`` on the plate, at the contact point), ``a = a0 + A f``
        with ``A = M_c^-1 J^T`` the loops' constrained response to the contact's
        Jacobian ``J`` (3, nv), three more solves with the factorisation that
        ``constraintDynamics`` just made. ``J A`` (3, 3) then gives the ``f`` that makes
        the material contact points accelerate as rolling requires (module docstring).

        Args:
            q, v: configuration (nq,) and velocity (nv,).
            tau: joint torques (nv,) (servo torques at the servo indices, zero elsewhere).
            contact: whether the ball rolls on the plate (else it flies freely).
            force: also return the contact force (else None: cheaper).
        """
        model, data = self.model, self._data
        a0 = pin.constraintDynamics(model, data, q, v, tau, self._loops, self._loop_datas,
                                    self.prox)
        if not contact:
            return a0.copy(), None
        bq, pq = self._slices
        b_lin, b_ang, p_lin, p_ang = self._twist_slices
        rot_p = pin.XYZQUATToSE3(q[pq]).rotation
        rot_b = pin.XYZQUATToSE3(q[bq]).rotation
        # The 3-vector algebra in floats (numpy costs ~1 us per operation on 3-vectors).
        rp, rb = rot_p.tolist(), rot_b.tolist()
        vp_l, wp_l, vb_l, wb_l = (v[i].tolist() for i in (p_lin, p_ang, b_lin, b_ang))
        wp, wb = _mv(rp, wp_l), _mv(rb, wb_l)
        normal = [rp[0][2], rp[1][2], rp[2][2]]
        qb, qp = q[bq].tolist(), q[pq].tolist()
        offset = [qb[0] - qp[0], qb[1] - qp[1], qb[2] - qp[2]]
        height = _dot(normal, offset)
        r = self._radius
        s_ball = [-r * normal[0], -r * normal[1], -r * normal[2]]
        s_plate = [offset[0] + s_ball[0], offset[1] + s_ball[1], offset[2] + s_ball[2]]
        # Contact Jacobian (3, nv): relative velocity of the material contact points (ball
        # minus plate) from the local twists [v_l, w_l]: [R, -[s]x R] per body.
        jac = self._jac
        jac[:, b_lin] = rot_b
        jac[:, b_ang] = _skew(-np.array(s_ball)) @ rot_b
        jac[:, p_lin] = -rot_p
        jac[:, p_ang] = _skew(np.array(s_plate)) @ rot_p
        self._steps_since_refresh += 1
        if self._response is None or self._steps_since_refresh >= self.contact_refresh:
            rhs = self._rhs
            rhs[self._n_loop_rows:] = jac.T
            self._response = data.constraint_chol.solve(rhs)[self._n_loop_rows:]
            self._rel_gain = jac @ self._response
            self._steps_since_refresh = 0
        # The points' relative acceleration with f = 0 is J a0 plus each body's velocity
        # terms R (w_l x v_l) + w x (w x s); rolling wants -r W x (W x n), W = w_b - w_p,
        # and the Baumgarte terms on the slip velocity J v and on the height.
        drift_b = _add(_mv(rb, _cross3(wb_l, vb_l)), _cross3(wb, _cross3(wb, s_ball)))
        drift_p = _add(_mv(rp, _cross3(wp_l, vp_l)), _cross3(wp, _cross3(wp, s_plate)))
        w_rel = [wb[0] - wp[0], wb[1] - wp[1], wb[2] - wp[2]]
        roll = _cross3(w_rel, _cross3(w_rel, normal))
        lift = self._kp * (height - self._surface - r)
        rhs3 = np.array([-r * roll[i] - lift * normal[i] - drift_b[i] + drift_p[i]
                         for i in range(3)])
        f = _solve3(self._rel_gain, rhs3 - jac @ (a0 + self._kd * v))
        a = a0 + self._response @ f
        if not force:
            return a, None
        force_plate = rot_p.T @ f
        return a, ContactForce(normal=float(force_plate[2]), tangential=force_plate[:2].copy())

    def _contact_jacobian(self, map_ball: np.ndarray, map_plate: np.ndarray) -> np.ndarray:
        """Relative velocity of the material contact points (ball minus plate), (3, nv)."""
        jac = np.zeros((3, self.model.nv))
        jac[:, self._ball_qv[1]] = map_ball
        jac[:, self._plate_qv[1]] = -map_plate
        return jac

    def constraint_jacobian(self, q: np.ndarray, contact: bool) -> np.ndarray:
        """Stacked Jacobian of the loops and of the contact's material points, (18 or 21, nv)."""
        models, datas, data = self._loops, self._loop_datas, self._data
        pin.computeJointJacobians(self.model, data, q)
        for cm, cd in zip(models, datas, strict=True):
            cm.calc(self.model, data, cd)
        loops = pin.getConstraintsJacobian(self.model, data, models, datas)
        if not contact:
            return loops
        plate, ball = self._bodies(q, np.zeros(self.model.nv))
        point = ball.origin - self._radius * plate.rotation[:, 2]
        jac = self._contact_jacobian(ball.point_map(point - ball.origin),
                                     plate.point_map(point - plate.origin))
        return np.vstack([loops, jac])

    def impact(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Velocity after an inelastic touchdown of the ball (loops and rolling hold), (nv,)."""
        return self.project_velocity(q, v, contact=True)

    def project_velocity(self, q: np.ndarray, v: np.ndarray, contact: bool) -> np.ndarray:
        """Project ``v`` onto the constraints' tangent space in the kinetic-energy metric.

        That is an inelastic impulse: the allowed velocity nearest in energy.
        """
        jac = self.constraint_jacobian(q, contact)
        data = self._kin_data
        pin.crba(self.model, data, q)
        mass = np.triu(data.M) + np.triu(data.M, 1).T  # crba includes the armature
        m_inv_jt = np.linalg.solve(mass, jac.T)
        correction = m_inv_jt @ np.linalg.lstsq(jac @ m_inv_jt, jac @ v, rcond=None)[0]
        return v - correction

    # ------------------------------------------------------------------ energy
    def energy(self, q: np.ndarray, v: np.ndarray) -> tuple[float, float]:
        """Kinetic and potential energy [J] of everything (armature included)."""
        d = self._kin_data
        kinetic = pin.computeKineticEnergy(self.model, d, q, v)
        kinetic += 0.5 * float(self.armature @ (v * v))
        potential = pin.computePotentialEnergy(self.model, d, q)
        return float(kinetic), float(potential)
