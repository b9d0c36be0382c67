"""The exact reduced ball model over one control tick, with its Jacobians (CasADi).

State ``x = [x_b, x_b', y_b, y_b', beta, alpha, omega_n]`` (eq. 21's six states and the
ball's spin about the plate normal, the exact model's fifth state), input
``u = [beta', alpha']`` (the plate rates, eq. 21's input). Over one tick of ``Ts`` the
plate goes from its angles ``theta_k`` to ``theta_k + Ts u_k`` about the plate frame
origin (no translation, ``gamma = 0``), along one of two profiles:

* ``"quintic"``: ``10 s^3 - 15 s^4 + 6 s^5`` (zero rate and acceleration at both ends: the
  servos move and stop within the tick), the profile of the reduced-model plant
  (:func:`stewart.ball.exact.exact_step_quintic`), so that the model predicts that plant
  exactly, the transport terms of the plate's angular acceleration included;
* ``"constant_rate"``: eq. 21's assumption, the rate constant over the tick (no angular
  acceleration); linearised at rest on a level plate it is eq. 21.

The ball follows the exact reduced dynamics (:func:`stewart.ball.derivation.exact_function`,
the machine-derived Newton-Euler solution, every transport term), integrated with RK4 in
``substeps`` steps per tick; the angles are the profile's own (exact). The tick's map
``x+ = F(x, u)`` and its Jacobians ``A = dF/dx``, ``B = dF/du`` are one CasADi function,
mapped over a horizon in one call (:meth:`ExactTickModel.linearise`), and condensed over
it in the same generated code (:meth:`ExactTickModel.condense`).

With ``compile=True`` the functions are generated as C (CasADi's code generator), compiled
with the system's C compiler and cached under the user's cache directory
(``$XDG_CACHE_HOME/stewart/nmpc``, else ``~/.cache/stewart/nmpc``), keyed by the hash of
the generated source; without a compiler (or when compiling fails) they run on CasADi's
virtual machine (:attr:`ExactTickModel.backend` says which).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from stewart.ball.base import BallParams
from stewart.ball.derivation import exact_function
from stewart.exceptions import InputError, plain

NX_EXACT, NU_EXACT = 7, 2
#: The plate's profiles within a tick (module docstring).
PLATE_MOTIONS = ("quintic", "constant_rate")
#: The ball's states in the model's state (the exact model's layout, :data:`STATE_LAYOUT`).
BALL_INDEX = (0, 1, 2, 3, 6)
_INT = ctypes.c_longlong             # (casadi_int of the generated code)
_PTR = ctypes.POINTER(ctypes.c_double)


def cache_dir() -> Path:
    """Where compiled model functions are kept: ``$XDG_CACHE_HOME/stewart/nmpc``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "stewart" / "nmpc"


def _profile(kind: str, s: float, dt: float) -> tuple[float, float, float]:
    """Angle fraction, rate and acceleration factors at tick fraction ``s``.

    The angle is ``theta_k + Ts u p``, the rate ``u v``, the acceleration ``u a``.
    """
    if kind == "constant_rate":
        return s, 1.0, 0.0
    return (s**3 * (10 - 15 * s + 6 * s * s), 30 * s * s * (1 - s) ** 2,
            60 * s * (1 - s) * (1 - 2 * s) / dt)


def tick_map_sx(ball: BallParams, dt: float, substeps: int, plate_motion: str
                ) -> tuple[ca.SX, ca.SX, ca.SX]:
    """``(x, u, F(x, u))`` as CasADi expressions (module docstring)."""
    x, u = ca.SX.sym("x", NX_EXACT), ca.SX.sym("u", NU_EXACT)
    rhs = exact_function()
    params = ca.DM([ball.radius, ball.height, ball.mass, ball.inertia_factor, ball.gravity])
    theta0 = x[4:6]                                # [beta, alpha]
    zero3 = ca.SX.zeros(3)

    def ball_dot(b: ca.SX, s: float) -> ca.SX:
        p, v, a = _profile(plate_motion, s, dt)
        beta, alpha = theta0[0] + dt * u[0] * p, theta0[1] + dt * u[1] * p
        pose = ca.vertcat(zero3, alpha, beta, 0)
        pose_dot = ca.vertcat(zero3, u[1] * v, u[0] * v, 0)
        pose_ddot = ca.vertcat(zero3, u[1] * a, u[0] * a, 0)
        return rhs(b, pose, pose_dot, pose_ddot, params)[0]

    b = x[list(BALL_INDEX)]
    h = dt / substeps
    for k in range(substeps):                     # (the stages of exact_step_quintic)
        s0, half = k / substeps, 0.5 / substeps
        k1 = ball_dot(b, s0)
        k2 = ball_dot(b + 0.5 * h * k1, s0 + half)
        k3 = ball_dot(b + 0.5 * h * k2, s0 + half)
        k4 = ball_dot(b + h * k3, s0 + 2 * half)
        b = b + h * (k1 + 2 * k2 + 2 * k3 + k4) / 6
    theta = theta0 + dt * u
    return x, u, ca.vertcat(b[0:4], theta, b[4])


def _compile(functions: list[ca.Function], name: str) -> Path | None:
    """The functions generated as C and compiled (cached): the library, None without a compiler."""
    compiler = shutil.which("gcc") or shutil.which("cc")
    if compiler is None:
        return None
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for f in functions:
        gen.add(f)
    with tempfile.TemporaryDirectory() as tmp:
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            gen.generate()
            source = Path(tmp, f"{name}.c").read_text()
        finally:
            os.chdir(cwd)
    digest = hashlib.sha256(source.encode()).hexdigest()[:16]
    folder = cache_dir()
    library = folder / f"{name}_{digest}.so"
    if not library.exists():
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                c_file, so_file = Path(tmp, f"{name}.c"), Path(tmp, f"{name}.so")
                c_file.write_text(source)
                subprocess.run([compiler, "-O2", "-fPIC", "-shared", str(c_file), "-o",
                                str(so_file), "-lm"], check=True, capture_output=True,
                               timeout=300)
                so_file.replace(library)             # (atomic: no half-written library)
        except (OSError, subprocess.SubprocessError):
            return None
    return library


def _named(f: ca.Function, name: str) -> ca.Function:
    """``f`` wrapped in a function called ``name`` (for the generated code's symbols)."""
    args = f.mx_in()
    return ca.Function(name, args, f.call(args))


class _CFunction:
    """A generated function called through ctypes (about 2 us a call; CasADi's own: ~50 us).

    Arguments and results are float arrays in CasADi's column-major layout, i.e. the
    transposes as C arrays: a (rows, cols) argument is passed as a C-contiguous
    (cols, rows) array (or anything that broadcasts to it) and a result comes back the
    same way (one kept array per result, overwritten by the next call). The arguments are
    copied into kept arrays whose addresses the call's pointer table holds from the
    start: a call converts no pointers (``ndarray.ctypes`` costs 3 us an argument).
    """

    def __init__(self, library: ctypes.CDLL, f: ca.Function) -> None:
        name = f.name()
        sizes = [_INT() for _ in range(4)]
        getattr(library, f"{name}_work")(*[ctypes.byref(v) for v in sizes])
        n_arg, n_res, n_iw, n_w = (max(v.value, 1) for v in sizes)
        function = getattr(library, name)
        self._f = ctypes.CFUNCTYPE(ctypes.c_int, *[ctypes.c_void_p] * 4, ctypes.c_int)(
            ctypes.cast(function, ctypes.c_void_p).value)
        self.results = [np.zeros((f.size2_out(i), f.size1_out(i))) for i in range(f.n_out())]
        self.arguments = [np.zeros((f.size2_in(i), f.size1_in(i))) for i in range(f.n_in())]
        self._arg = (_PTR * n_arg)(*[a.ctypes.data_as(_PTR) for a in self.arguments])
        self._res = (_PTR * n_res)(*[r.ctypes.data_as(_PTR) for r in self.results])
        self._iw, self._w = (_INT * n_iw)(), (ctypes.c_double * n_w)()
        self._pointers = tuple(ctypes.addressof(v) for v in (self._arg, self._res, self._iw,
                                                             self._w))

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        for kept, a in zip(self.arguments, args, strict=True):
            kept[...] = a
        if self._f(*self._pointers, 0):
            raise RuntimeError("a generated NMPC model function failed")
        return self.results


class _VMFunction:
    """A CasADi function on its virtual machine, with :class:`_CFunction`'s layout."""

    def __init__(self, f: ca.Function) -> None:
        self._f = f

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        out = self._f(*[np.asarray(a, dtype=float).T for a in args])
        out = out if isinstance(out, (list, tuple)) else [out]
        return [np.asarray(o).T for o in out]


def condensing_function(lin: ca.Function, horizon: int) -> ca.Function:
    """The horizon's linearisation condensed to the rates.

    ``(nodes (7, N), inputs (2, N)) -> (free (7N), phi (7N, 7), gamma (7N, 2N))``: the
    states ``x_1..x_N`` stacked are ``free + phi (x_0 - nodes_0) + gamma U`` to first
    order (multiple shooting: the gaps ``F(s_k, u_k) - s_{k+1}`` propagated).
    """
    n, nx, nu = horizon, NX_EXACT, NU_EXACT
    nodes, inputs = ca.MX.sym("nodes", nx, n), ca.MX.sym("inputs", nu, n)
    f_nodes, a_all, b_all = lin(nodes, inputs)
    x_k, g_k, p_k = nodes[:, 0], ca.MX(nx, n * nu), ca.MX.eye(nx)
    free, phi, gamma = [], [], []
    for k in range(n):
        a = a_all[:, k * nx:(k + 1) * nx]
        x_k = f_nodes[:, k] + a @ (x_k - nodes[:, k])
        g_k = a @ g_k + ca.horzcat(ca.MX(nx, k * nu), b_all[:, k * nu:(k + 1) * nu],
                                   ca.MX(nx, (n - k - 1) * nu))
        p_k = a @ p_k
        free.append(x_k)
        gamma.append(g_k)
        phi.append(p_k)
    gamma_all = ca.vertcat(*gamma)
    outputs = [ca.vertcat(*free) - gamma_all @ ca.vec(inputs), ca.vertcat(*phi), gamma_all]
    return ca.Function("nmpc_condense", [nodes, inputs], [ca.densify(o) for o in outputs])


class ExactTickModel:
    """``x+ = F(x, u)`` of the exact reduced model over one tick, with ``A`` and ``B``.

    Args:
        ball: the ball (radius, height of its centre above the plate frame origin, ...).
        dt: the tick ``Ts`` [s].
        substeps: RK4 steps per tick.
        plate_motion: the plate's profile within a tick (:data:`PLATE_MOTIONS`).
        horizon: N, the length of the mapped calls (:meth:`linearise`, :meth:`simulate`).
        compile: generate and compile C (module docstring); False: CasADi's VM.

    Attributes:
        backend: ``"compiled C"`` or ``"CasADi VM"``.
    """

    def __init__(self, ball: BallParams, dt: float, substeps: int = 5,
                 plate_motion: str = "quintic", horizon: int = 20, compile: bool = True) -> None:
        if plate_motion not in PLATE_MOTIONS:
            raise InputError(f"plate_motion must be one of {PLATE_MOTIONS}; got "
                             f"{plain(plate_motion)}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise InputError(f"substeps = {plain(substeps)}: must be an int >= 1")
        self.ball, self.dt, self.substeps, self.N = ball, float(dt), substeps, horizon
        x, u, nxt = tick_map_sx(ball, self.dt, substeps, plate_motion)
        step = ca.Function("nmpc_step", [x, u], [nxt], ["x", "u"], ["x_next"])
        jac = ca.Function("nmpc_step_jac", [x, u],
                          [nxt, ca.densify(ca.jacobian(nxt, x)), ca.densify(ca.jacobian(nxt, u))],
                          ["x", "u"], ["x_next", "A", "B"])
        lin = jac.map(horizon, "serial")
        roll = step.mapaccum("nmpc_roll", horizon)
        functions = [step, jac, _named(lin, "nmpc_lin"), _named(roll, "nmpc_roll"),
                     condensing_function(lin, horizon)]
        library = _compile(functions, "nmpc_exact") if compile else None
        if library is not None:
            lib = ctypes.CDLL(str(library))
            wrapped = [_CFunction(lib, f) for f in functions]
            self.backend = "compiled C"
        else:
            wrapped = [_VMFunction(f) for f in functions]
            self.backend = "CasADi VM"
        self._step, self._jac, self._lin, self._roll, self._condense = wrapped

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``F(x, u)`` (7,) for the state ``x`` (7,) and the rates ``u`` (2,)."""
        return self._step(x, u)[0].ravel().copy()

    def jacobians(self, x: np.ndarray, u: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(F (7,), A (7, 7), B (7, 2))`` at ``(x, u)``."""
        nxt, a, b = self._jac(x, u)
        return nxt.ravel().copy(), a.T.copy(), b.T.copy()

    def linearise(self, nodes: np.ndarray, inputs: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``F``, ``A``, ``B`` at N pairs ``(nodes[k], inputs[k])`` in one call.

        ``nodes`` (N, 7), ``inputs`` (N, 2); returns ``F`` (N, 7), ``A`` (N, 7, 7),
        ``B`` (N, 7, 2) (new arrays).
        """
        nxt, a, b = self._lin(nodes, inputs)       # (column-major: the transposes)
        n = self.N
        return (nxt.copy(), a.reshape(n, NX_EXACT, NX_EXACT).transpose(0, 2, 1).copy(),
                b.reshape(n, NU_EXACT, NX_EXACT).transpose(0, 2, 1).copy())

    def condense(self, nodes: np.ndarray, inputs: np.ndarray, copy: bool = True
                 ) -> tuple[np.ndarray, ...]:
        """:func:`condensing_function` at the nodes (N, 7) and inputs (N, 2).

        Returns ``free (7N,)``, ``phi (7N, 7)`` and ``gamma (7N, 2N)``: new arrays, or
        with ``copy=False`` views of the kept results (``phi`` and ``gamma`` Fortran
        ordered), which the next call of :meth:`condense` overwrites.
        """
        free, phi, gamma = self._condense(nodes, inputs)
        if not copy:
            return free.ravel(), phi.T, gamma.T
        return free.ravel().copy(), phi.T.copy(), gamma.T.copy()

    def simulate(self, x0: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """States ``x_0..x_N`` (N+1, 7) from ``x0`` (7,) under the rates ``inputs`` (N, 2)."""
        xs = self._roll(x0, inputs)[0]
        return np.vstack([np.asarray(x0, float)[None, :], xs])
