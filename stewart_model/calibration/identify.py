"""Identification: which parameters the data determine, and their least-squares estimates.

:func:`identifiability` looks at the SVD of the scaled identification Jacobian (each
column multiplied by the parameter's typical error, :func:`typical_scale`): its singular
values say how well each combination of parameters is determined, the right singular
vectors of the small ones name the combinations the data cannot see. A pivoted QR picks,
for each such combination, the parameter that is kept at its nominal value (reported,
never silently fitted). :func:`calibrate` then solves the weighted, robust nonlinear least
squares problem over the identifiable parameters (scipy's trust-region reflective method
with bounds and the analytic Jacobian) and returns estimates with standard deviations
``sqrt(diag(s^2 (J^T J)^-1))``, ``s^2`` the residual's noise estimate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import qr
from scipy.optimize import least_squares

from stewart.calibration.data import CalibrationData, Kind, check_servo_limits
from stewart.calibration.model import (
    PARAMETER_NAMES,
    MeasurementModel,
    NoiseLevels,
    is_angle,
    params_to_vector,
    resolve_names,
    typical_scale,
    vector_to_params,
)
from stewart.exceptions import InputError, plain
from stewart.params import PlatformParams

LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")
#: A row is reported as an outlier when its weighted residual exceeds this many noise
#: deviations per measured value after the fit.
OUTLIER_SIGMAS = 5.0


def bound_width(name: str) -> float:
    """Half width of the box around the nominal value that an estimate must stay in."""
    if name.startswith("servo_zero_offset"):
        return np.radians(10.0)
    if name.startswith(("base_angle", "plate_angle")):
        return np.radians(5.0)
    if name.startswith("base_tilt"):
        return 0.1
    if name.startswith("film_a"):
        return 0.3
    if name.startswith("film_b"):
        return 0.02
    return 5e-3


def default_free(data: CalibrationData) -> tuple[str, ...]:
    """The parameters that the kinds present in the data can address."""
    groups = []
    if data.count(Kind.POSE) or data.count(Kind.TILT) or data.count(Kind.LEVEL):
        groups.append("geometry")
    if data.count(Kind.TILT) or data.count(Kind.LEVEL):
        groups.append("base_tilt")
    if data.count(Kind.FILM):
        groups.append("film")
    return resolve_names(groups)


@dataclass(frozen=True)
class CalibrationSettings:
    """How to calibrate.

    Attributes:
        free: the parameters to estimate (names or groups, see
            :data:`~stewart.calibration.model.GROUPS`); ``None``: every parameter the
            data's kinds can address (:func:`default_free`).
        fix: parameters kept at their nominal value even if ``free`` names them.
        noise: the measurement noise levels (the residuals' weights).
        loss: scipy's robust loss (``soft_l1``: quadratic up to ``f_scale``, then linear).
        f_scale: where the robust loss turns linear, in noise standard deviations.
        min_information: a combination of parameters is identifiable when the data
            determine it to ``1 / min_information`` of a typical error or better, i.e. when
            its singular value in the scaled, weighted Jacobian is at least this (a
            realistic error of it moves the residuals by that many noise deviations).
        max_nfev: cap on function evaluations (each one is a forward kinematics per row).
    """

    free: tuple[str, ...] | None = None
    fix: tuple[str, ...] = ()
    noise: NoiseLevels = field(default_factory=NoiseLevels)
    loss: str = "soft_l1"
    f_scale: float = 3.0
    min_information: float = 1.0
    max_nfev: int = 100

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise InputError(f"loss = {plain(self.loss)}: allowed {', '.join(LOSSES)}")
        if not 0.0 < self.f_scale <= 100.0:
            raise InputError(f"f_scale = {plain(self.f_scale)}: allowed (0, 100]")
        if not 0.0 < self.min_information <= 1e3:
            raise InputError(f"min_information = {plain(self.min_information)}: allowed (0, 1000]")
        if not 1 <= self.max_nfev <= 10_000:
            raise InputError(f"max_nfev = {plain(self.max_nfev)}: allowed [1, 10000]")


@dataclass(frozen=True)
class Identifiability:
    """What the data determine.

    Attributes:
        names: the parameters examined (the freed ones), (n,).
        singular_values: of the scaled, weighted Jacobian, descending, (n,).
        identifiable: per parameter, whether it is estimated, (n,).
        combinations: per unidentifiable direction, the parameters that make it up with
            their coefficients (of the scaled singular vector), largest first.
        condition_number: of the identifiable columns (scaled).
    """

    names: tuple[str, ...]
    singular_values: np.ndarray
    identifiable: np.ndarray
    combinations: list[list[tuple[str, float]]]
    condition_number: float

    @property
    def fixed(self) -> tuple[str, ...]:
        """The parameters kept at nominal because the data cannot determine them."""
        return tuple(n for n, ok in zip(self.names, self.identifiable, strict=True) if not ok)

    def describe(self) -> list[str]:
        """One sentence per unidentifiable combination."""
        out = []
        for combo in self.combinations:
            terms = " and ".join(name for name, _ in combo[:4])
            out.append(f"{terms} {'together are' if len(combo) > 1 else 'is'} not "
                       "identifiable from these data")
        return out


def identifiability(jacobian: np.ndarray, names: tuple[str, ...],
                    min_information: float = 1.0) -> Identifiability:
    """SVD and pivoted-QR analysis of a weighted Jacobian (M, n) over ``names``.

    Columns are scaled by :func:`typical_scale` first: a singular value ``s`` then means
    that a unit combination of realistic errors moves the weighted residuals by ``s``
    noise deviations, i.e. the data determine it to ``1/s`` of a typical error. Values
    below ``min_information`` (and a relative 1e-9 for numerical rank) are unidentifiable;
    the pivoted QR of the scaled Jacobian names one parameter per such direction to keep
    at its nominal value.
    """
    scale = np.array([typical_scale(n) for n in names])
    scaled = jacobian * scale
    s = np.linalg.svd(scaled, compute_uv=False)
    _, vt = np.linalg.svd(scaled, full_matrices=True)[1:]
    s_full = np.zeros(len(names))
    s_full[:s.size] = s
    small = (s_full < min_information) | (s_full < 1e-9 * max(s_full[0], 1e-300))
    combinations = []
    for vec in vt[small]:
        order = np.argsort(-np.abs(vec))
        keep = [i for i in order if abs(vec[i]) > 0.1 * abs(vec[order[0]])]
        combinations.append([(names[i], float(vec[i])) for i in keep])
    identifiable = np.ones(len(names), bool)
    n_bad = int(np.count_nonzero(small))
    if n_bad:
        _, _, piv = qr(scaled, mode="economic", pivoting=True)
        identifiable[piv[len(names) - n_bad:]] = False
    cond = float(np.linalg.cond(scaled[:, identifiable])) if identifiable.any() else np.inf
    return Identifiability(tuple(names), s_full, identifiable, combinations, cond)


@dataclass(frozen=True)
class CalibrationProblem:
    """A data set, the nominal platform and the settings.

    Attributes:
        nominal: the platform to start from (its values stay for fixed parameters).
        data: the experiments.
        settings: see :class:`CalibrationSettings`.
    """

    nominal: PlatformParams
    data: CalibrationData
    settings: CalibrationSettings = field(default_factory=CalibrationSettings)


@dataclass(frozen=True)
class CalibrationResult:
    """The outcome of :func:`calibrate`.

    Attributes:
        found: the solver converged and every estimate is inside its bounds.
        params: the calibrated platform (nominal values for fixed parameters).
        names: every parameter name (50,); ``x_nominal``, ``x``, ``std`` follow it.
        x_nominal, x: nominal and estimated values (SI, radians), (50,).
        std: standard deviations (NaN for parameters not estimated), (50,).
        covariance: of the estimates (with the kept parameters' effect), zero rows and
            columns for the parameters not estimated, (50, 50).
        estimated: which parameters were estimated, (50,).
        identifiability: the analysis of the freed parameters at the nominal values.
        residuals_before, residuals_after: raw residuals (SI, radians), (M,).
        row_of_residual: which experiment each residual entry belongs to, (M,).
        sigmas: each residual's noise level, (M,).
        noise_scale: ``s``, the RMS of the weighted residuals corrected for the degrees
            of freedom (about 1 when the noise levels are right and the model fits); with
            a robust loss, from the median absolute weighted residual instead.
        outliers: the rows whose residual after the fit is beyond 5 noise deviations.
        cost_before, cost_after: half the sum of squared weighted residuals.
        iterations: function evaluations used.
        message: the solver's message.
        solve_time: wall time [s].
    """

    found: bool
    params: PlatformParams
    names: tuple[str, ...]
    x_nominal: np.ndarray
    x: np.ndarray
    std: np.ndarray
    covariance: np.ndarray
    estimated: np.ndarray
    identifiability: Identifiability
    residuals_before: np.ndarray
    residuals_after: np.ndarray
    row_of_residual: np.ndarray
    sigmas: np.ndarray
    noise_scale: float
    outliers: tuple[str, ...]
    cost_before: float
    cost_after: float
    iterations: int
    message: str
    solve_time: float

    def estimates_table(self) -> list[dict]:
        """Per parameter: name, nominal, estimate, change, std, unit (reported units)."""
        rows = []
        for k, name in enumerate(self.names):
            factor, unit = ((np.degrees(1.0), "deg") if is_angle(name) else
                            (1.0, "-") if name.startswith("film_a") else (1e3, "mm"))
            status = ("estimated" if self.estimated[k] else
                      "not identifiable" if name in self.identifiability.fixed else "fixed")
            rows.append({"name": name, "unit": unit, "nominal": self.x_nominal[k] * factor,
                         "estimate": self.x[k] * factor,
                         "change": (self.x[k] - self.x_nominal[k]) * factor,
                         "std": self.std[k] * factor, "status": status})
        return rows


def _free_indices(problem: CalibrationProblem) -> np.ndarray:
    s = problem.settings
    free = resolve_names(s.free) if s.free is not None else default_free(problem.data)
    fixed = set(resolve_names(s.fix))
    return np.array([PARAMETER_NAMES.index(n) for n in free if n not in fixed], dtype=int)


def calibrate(problem: CalibrationProblem, progress: bool = False) -> CalibrationResult:
    """Estimate the freed, identifiable parameters from the data.

    Raises:
        InputError: too few experiments for the freed parameters, a row the platform cannot
            reach, a commanded angle beyond the servo limits (the message names the row).
    """
    t0 = time.perf_counter()
    data, nominal, s = problem.data, problem.nominal, problem.settings
    check_servo_limits(data, nominal)
    model = MeasurementModel(nominal, data, s.noise)
    free = _free_indices(problem)
    if free.size == 0:
        raise InputError("no parameter is free: --free and --fix leave nothing to estimate")
    if model.n_residuals <= free.size:
        raise InputError(
            f"too few experiments: {len(data)} rows give {model.n_residuals} measured "
            f"values for {free.size} free parameters; add experiments (a pose row gives 6 "
            "values, tilt, level and film rows 2 each) or free fewer parameters")
    x_nominal = params_to_vector(nominal)
    r0 = model.residuals(x_nominal)
    jac0 = model.jacobian(x_nominal)[:, free]
    names = tuple(PARAMETER_NAMES[i] for i in free)
    ident = identifiability(jac0, names, s.min_information)
    est = free[ident.identifiable]
    scale = np.array([typical_scale(PARAMETER_NAMES[i]) for i in est])

    # Solved for the scaled deviation z = (x - x_nominal) / scale, from z = 0: scipy's
    # first trust region is then one typical error wide (not |x_nominal / scale|).
    def full(z: np.ndarray) -> np.ndarray:
        x = x_nominal.copy()
        x[est] += z * scale
        return x

    def fun(z: np.ndarray) -> np.ndarray:
        return model.residuals(full(z))

    def jac(z: np.ndarray) -> np.ndarray:
        return model.jacobian(full(z))[:, est] * scale

    width = np.array([bound_width(PARAMETER_NAMES[i]) for i in est]) / scale
    sol = least_squares(fun, np.zeros(est.size), jac=jac, bounds=(-width, width),
                        loss=s.loss, f_scale=s.f_scale, method="trf", max_nfev=s.max_nfev,
                        verbose=2 if progress else 0)
    x = full(sol.x)
    lost = model.unassembled(x)
    if lost.size:
        raise InputError(f"{data.labels[lost[0]]}: the fitted platform cannot reach this row's "
                         "commanded servo angles; check the row or fix more parameters")
    r1 = model.residuals(x)
    j1 = model.jacobian(x)[:, est]
    dof = max(model.n_residuals - est.size, 1)
    if s.loss == "linear":
        noise_scale = float(np.sqrt(np.sum(r1**2) / dof))
    else:   # robust: the median absolute residual, which outliers do not inflate
        noise_scale = float(1.4826 * np.median(np.abs(r1)) * np.sqrt(model.n_residuals / dof))
    row_norm = np.sqrt(np.bincount(model.row_of_residual, r1**2, minlength=len(data)))
    block = np.bincount(model.row_of_residual, minlength=len(data))
    outliers = tuple(data.labels[i] for i in np.flatnonzero(
        row_norm > OUTLIER_SIGMAS * max(noise_scale, 1.0) * np.sqrt(block)))
    # Covariance in scaled coordinates (better conditioned), then back.
    u, sv, vt = np.linalg.svd(j1 * scale, full_matrices=False)
    inv = np.where(sv > 1e-12 * sv[0], 1.0 / sv**2, 0.0)
    cov = (vt.T * inv) @ vt * np.outer(scale, scale) * noise_scale**2
    # The parameters kept at nominal are uncertain by about their typical error: their
    # effect on the estimates is added ("consider" covariance), and it is their std.
    kept = free[~ident.identifiable]
    std = np.full(len(PARAMETER_NAMES), np.nan)
    if kept.size:
        scale_kept = np.array([typical_scale(PARAMETER_NAMES[i]) for i in kept])
        j_kept = model.jacobian(x)[:, kept] * scale_kept
        sens = -((vt.T * np.where(sv > 1e-12 * sv[0], 1.0 / sv, 0.0)) @ u.T) @ j_kept
        cov = cov + (sens * scale[:, None]) @ (sens * scale[:, None]).T
        std[kept] = scale_kept
    std[est] = np.sqrt(np.diag(cov))
    covariance = np.zeros((len(PARAMETER_NAMES), len(PARAMETER_NAMES)))
    covariance[np.ix_(est, est)] = cov
    estimated = np.zeros(len(PARAMETER_NAMES), bool)
    estimated[est] = True
    at_bound = np.abs(sol.x) >= width * (1 - 1e-9)
    message = sol.message
    if at_bound.any():
        message += "; at a bound: " + ", ".join(PARAMETER_NAMES[i] for i in est[at_bound])
    calibrated = vector_to_params(nominal, x, name=f"{nominal.name}_calibrated"
                                  if not nominal.name.endswith("_calibrated") else None)
    sig = model.sigmas()
    return CalibrationResult(
        found=bool(sol.success) and not at_bound.any(), params=calibrated,
        names=PARAMETER_NAMES, x_nominal=x_nominal, x=x, std=std, covariance=covariance,
        estimated=estimated,
        identifiability=ident, residuals_before=r0 * sig, residuals_after=r1 * sig,
        row_of_residual=model.row_of_residual, sigmas=sig, noise_scale=noise_scale,
        outliers=outliers,
        cost_before=0.5 * float(r0 @ r0), cost_after=0.5 * float(r1 @ r1),
        iterations=int(sol.nfev), message=message, solve_time=time.perf_counter() - t0)


def residual_summary(result: CalibrationResult, data: CalibrationData) -> dict:
    """RMS residuals per kind and quantity, before and after, in reported units."""
    kinds = data.kinds[result.row_of_residual]
    out: dict[str, dict] = {}
    layout = {Kind.TILT: [("tilt", "deg", 2)], Kind.LEVEL: [("tilt", "deg", 2)],
              Kind.POSE: [("position", "mm", 3), ("angle", "deg", 3)],
              Kind.FILM: [("reading", "mm", 2)]}
    for kind, parts in layout.items():
        mask = kinds == kind.value
        if not mask.any():
            continue
        before = result.residuals_before[mask].reshape(-1, sum(p[2] for p in parts))
        after = result.residuals_after[mask].reshape(before.shape)
        sig = result.sigmas[mask].reshape(before.shape)
        entry = {}
        col = 0
        for quantity, unit, width in parts:
            factor = np.degrees(1.0) if unit == "deg" else 1e3
            sl = slice(col, col + width)
            entry[quantity] = {
                "unit": unit,
                "rms_before": float(np.sqrt(np.mean(before[:, sl] ** 2)) * factor),
                "rms_after": float(np.sqrt(np.mean(after[:, sl] ** 2)) * factor),
                "noise": float(sig[0, col] * factor)}
            col += width
        out[kind.value] = entry
    return out
