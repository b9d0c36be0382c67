"""``stewart study servo-lag``: the servos as the controllers see them, identified.

Runs both identifications on the full model of a platform, the servo lag
(:func:`stewart.validation.identification.identify_servo_lag`: delay and lag from the
plate-angle steps) and the plate's compliance
(:func:`stewart.validation.compliance.identify_compliance`: the closed-loop regression and
the static sag), compares them with the values the controllers use
(:data:`stewart.control.models.servo_lag.IDENTIFIED_LAG`,
:data:`stewart.control.settings_file.PLATFORM_MODEL`), and writes ``identification.json``,
``identification.md`` and ``identification.png`` (the step responses with both fits; the
plate angle that the lag does not explain against the ball's position, with the fitted
slope) into the output folder.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stewart.control.models.servo_lag import IDENTIFIED_LAG, ServoLag
from stewart.control.settings_file import PLATFORM_MODEL
from stewart.model import StewartModel
from stewart.validation.compliance import (
    DURATION,
    ComplianceIdentification,
    identify_compliance,
    lag_prediction,
)
from stewart.validation.identification import LagIdentification, identify_servo_lag


@dataclass(frozen=True)
class ServoStudy:
    """Both identifications.

    Attributes:
        lag: the servo lag's fits (:class:`LagIdentification`).
        compliance: the compliance's (:class:`ComplianceIdentification`).
    """

    lag: LagIdentification
    compliance: ComplianceIdentification

    def summary(self) -> dict:
        """The figures as plain numbers (SI units), beside the controllers' defaults."""
        second, first, fit = self.lag.second, self.lag.first, self.compliance.fit
        return {
            "lag_order_2": {"delay_s": second.delay, "natural_frequency_rad_s":
                            second.natural_frequency, "damping_ratio": second.damping_ratio,
                            "gain": second.gain, "rms_percent": second.rms_percent,
                            "max_percent": second.max_percent},
            "lag_order_1": {"delay_s": first.delay, "time_constant_s": first.time_constant,
                            "gain": first.gain, "rms_percent": first.rms_percent,
                            "max_percent": first.max_percent},
            "plate_rate_limit_rad_s": self.lag.plate_rate_limit,
            "compliance_rad_m": fit.kappa,
            "compliance_beta_rad_m": fit.kappa_beta,
            "compliance_alpha_rad_m": fit.kappa_alpha,
            "compliance_r_squared": fit.r_squared.tolist(),
            "compliance_ticks": fit.samples,
            "static_sag": [{"distance_m": d, "tilt_rad": t} for d, t in
                           self.compliance.sag],
            "used": {"delay_s": IDENTIFIED_LAG.delay,
                     "natural_frequency_rad_s": IDENTIFIED_LAG.natural_frequency,
                     "damping_ratio": IDENTIFIED_LAG.damping_ratio,
                     "compliance_rad_m": PLATFORM_MODEL.compliance},
        }

    def lines(self) -> list[str]:
        """The report's lines."""
        used = (f"the controllers use: order 2, delay {1e3 * IDENTIFIED_LAG.delay:.2f} ms, "
                f"wn = {IDENTIFIED_LAG.natural_frequency:.1f} rad/s, zeta = "
                f"{IDENTIFIED_LAG.damping_ratio:.3f}; compliance "
                f"{PLATFORM_MODEL.compliance:.3f} rad/m")
        return ["servo lag (plate-angle steps):", *("  " + s for s in self.lag.lines()),
                "compliance (closed-loop square, the eq. 21 MPC):",
                *("  " + s for s in self.compliance.lines()), used]


def run_servo_study(stewart: StewartModel, duration: float = DURATION) -> ServoStudy:
    """Both identifications on ``stewart``'s full model (about 10 s here)."""
    return ServoStudy(identify_servo_lag(stewart), identify_compliance(stewart, duration))


def _plot(study: ServoStudy, path: Path, lag: ServoLag = IDENTIFIED_LAG) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for r in study.lag.responses:
        ax1.plot(1e3 * r.t, r.angle / r.amplitude, color="0.6", lw=0.8)
    t = study.lag.responses[0].t
    for fit, style in ((study.lag.second, "-"), (study.lag.first, "--")):
        ax1.plot(1e3 * t, fit.response(t), "k" + style, lw=1.5,
                 label=f"order {fit.order} fit")
    ax1.set(xlabel="time after the command [ms]", ylabel="plate angle / step [-]",
            title="plate-angle steps on the full model (grey)")
    ax1.legend()
    rec, fit = study.compliance.record, study.compliance.fit
    residual = rec.actual - lag_prediction(rec.commanded, rec.dt, lag)
    first = len(rec.commanded) - fit.samples
    for axis, (name, sign, colour) in enumerate((("beta on x_b", 1.0, "C0"),
                                                 ("alpha on y_b", -1.0, "C1"))):
        x = 1e3 * rec.ball[first:, axis]
        ax2.plot(x, 1e3 * sign * residual[first:, axis], ".", ms=2, color=colour,
                 alpha=0.4, label=name)
    xs = np.linspace(-60, 60, 2)
    ax2.plot(xs, fit.kappa * xs, "k-", lw=1.5, label=f"kappa = {fit.kappa:.4f} rad/m")
    ax2.set(xlabel="ball position [mm]", ylabel="plate angle not explained by the lag "
            "[mrad]", title="compliance: closed-loop square on the full model")
    ax2.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_servo_study(study: ServoStudy, out: str | Path) -> dict[str, Path]:
    """``identification.json``, ``.md`` and ``.png`` in ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "identification.json", "table": out / "identification.md"}
    paths["json"].write_text(json.dumps(study.summary(), indent=2) + "\n")
    paths["table"].write_text("\n".join(study.lines()) + "\n")
    paths["plot"] = _plot(study, out / "identification.png")
    return paths
