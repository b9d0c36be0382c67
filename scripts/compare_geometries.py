"""Compare candidate (r_b, r_p, r_m, d) for the default platform; prints a Markdown table.

Table II's angles are kept; every candidate is judged with the project's own Pinocchio
model: condition number of the platform Jacobian (translations scaled by r_p) at home and
over the operating box |alpha|, |beta| <= 0.2 rad (a 9x9 grid, corners included), the
largest servo angle the box needs, and whether the whole box is reachable within the servo
and passive-joint limits. Run: `python scripts/compare_geometries.py`.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from stewart import geometry as geo
from stewart.exceptions import ParameterError
from stewart.kinematics.closed_loop import Kinematics
from stewart.kinematics.loops import condition_number
from stewart.model import build_model
from stewart.params import load_params

CANDIDATES = [  # r_b, r_p, r_m, d [m]
    (0.100, 0.120, 0.035, 0.120),   # rods almost vertical: the badly conditioned case
    (0.100, 0.100, 0.035, 0.120),
    (0.100, 0.075, 0.035, 0.110),
    (0.090, 0.070, 0.035, 0.100),
    (0.080, 0.080, 0.040, 0.090),
    (0.080, 0.070, 0.040, 0.090),   # the default
    (0.080, 0.060, 0.040, 0.090),
]


def evaluate(r_b: float, r_p: float, r_m: float, d: float) -> list[str]:
    base = load_params()
    try:
        params = base.with_changes(base_radius=r_b, plate_joint_radius=r_p, arm_length=r_m,
                                   rod_length=d)
    except ParameterError as exc:
        return [f"{r_b:.3f}", f"{r_p:.3f}", f"{r_m:.3f}", f"{d:.3f}", "-", "-", "-", "-", "-",
                f"invalid: {exc}"]
    sm = build_model(params)
    kin = Kinematics(sm)
    home = geo.home_pose(params)
    rods = (geo.plate_points_in_base(params, home[None])[0]
            - geo.arm_tips(params, np.zeros(6)))
    inclination = math.degrees(math.acos(rods[0, 2] / np.linalg.norm(rods[0])))
    cond_home = condition_number(kin.platform_jacobian(sm.q_home), r_p)
    worst, servo_max, reachable = cond_home, 0.0, True
    q_prev = None
    for a, b in itertools.product(np.linspace(-0.2, 0.2, 9), repeat=2):
        result = kin.inverse(home + np.array([0, 0, 0, a, b, 0]), q_init=q_prev)
        if not result.found:
            reachable = False
            continue
        q_prev = result.q
        worst = max(worst, condition_number(kin.platform_jacobian(result.q), r_p))
        servo_max = max(servo_max, float(np.max(np.abs(result.servo_angles))))
    return [f"{r_b:.3f}", f"{r_p:.3f}", f"{r_m:.3f}", f"{d:.3f}", f"{home[2] * 1e3:.1f}",
            f"{inclination:.1f}", f"{cond_home:.1f}", f"{worst:.1f}",
            f"{math.degrees(servo_max):.1f}", "yes" if reachable else "no"]


def main() -> None:
    header = ["r_b [m]", "r_p [m]", "r_m [m]", "d [m]", "home z [mm]", "rod tilt [deg]",
              "cond home", "cond box (worst)", "max servo in box [deg]", "box reachable"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for candidate in CANDIDATES:
        print("| " + " | ".join(evaluate(*candidate)) + " |")


if __name__ == "__main__":
    main()
