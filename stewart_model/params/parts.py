"""The parts of a platform's parameters: a moving link, the servo's limits, the servo model.

Each is a frozen dataclass; :class:`LinkParams` and :class:`ServoDynamicsParams` validate
themselves on request (``validated``), which :class:`~stewart.params.PlatformParams` calls.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from stewart.checks import check_range, check_vector
from stewart.exceptions import ParameterError


def check_inertia(name: str, value: Any) -> tuple[float, float, float]:
    """Principal moments [kg m^2], (3,): each in (0, 10], together a triangle (a real body)."""
    inertia = check_vector(name, value, 3, 0.0, 10.0, unit="kg m^2")
    a, b, c = inertia
    if a + b < c or b + c < a or a + c < b:
        raise ParameterError(name, value, "principal moments that satisfy the triangle "
                             "inequality (Ixx + Iyy >= Izz, and so on)")
    return inertia  # type: ignore[return-value]


@dataclass(frozen=True)
class LinkParams:
    """Mass properties and the visual/collision radius of one kind of moving link.

    Attributes:
        mass: mass [kg].
        inertia: principal moments about the link's centre of mass, in the link frame
            [kg m^2], shape (3,).
        radius: radius of the cylinder that draws the link and checks its collisions [m].
    """

    mass: float
    inertia: tuple[float, float, float]
    radius: float

    def validated(self, prefix: str) -> LinkParams:
        return LinkParams(
            mass=check_range(f"{prefix}.mass", self.mass, 0.0, 100.0, unit="kg"),
            inertia=check_inertia(f"{prefix}.inertia", self.inertia),
            radius=check_range(f"{prefix}.radius", self.radius, 0.0, 0.05, unit="m"),
        )


@dataclass(frozen=True)
class ServoParams:
    """Servo limits in the project's servo convention (see :mod:`stewart.geometry`).

    Attributes:
        angle_min: lower crank angle limit [rad].
        angle_max: upper crank angle limit [rad].
        max_speed: maximum crank speed [rad/s].
        body_size: servo body box (along the arm, across, vertical) [m], shape (3,).
    """

    angle_min: float
    angle_max: float
    max_speed: float
    body_size: tuple[float, float, float]


@dataclass(frozen=True)
class ServoDynamicsParams:
    """The servo model: command -> crank angle (see :mod:`stewart.dynamics.servo`).

    A command is delayed, quantised and rate-limited into a reference; the crank follows
    the reference through the servo's internal position loop, modelled as a PD torque on
    the crank with the motor's reflected inertia (armature), a deadband on the error and
    a torque limit. Its nominal response is a second-order lag.

    Attributes:
        transport_delay: from a command's arrival to the servo acting on it [s].
        quantisation: command resolution [rad] (1 us of PWM is about 0.0016 rad).
        deadband: position error the servo's loop ignores [rad].
        natural_frequency: nominal natural frequency of the position loop [rad/s].
        damping_ratio: nominal damping ratio of the position loop [-].
        armature: motor and gearbox inertia reflected to the crank [kg m^2].
        torque_limit: stall torque [N m].
    """

    transport_delay: float
    quantisation: float
    deadband: float
    natural_frequency: float
    damping_ratio: float
    armature: float
    torque_limit: float

    def validated(self) -> ServoDynamicsParams:
        return ServoDynamicsParams(
            transport_delay=check_range("servo_model.transport_delay", self.transport_delay,
                                         0.0, 0.1, open_low=False, unit="s"),
            quantisation=check_range("servo_model.quantisation", self.quantisation, 0.0,
                                      0.1, open_low=False, unit="rad"),
            deadband=check_range("servo_model.deadband", self.deadband, 0.0, 0.1,
                                  open_low=False, unit="rad"),
            natural_frequency=check_range("servo_model.natural_frequency",
                                           self.natural_frequency, 1.0, 2000.0,
                                           unit="rad/s"),
            damping_ratio=check_range("servo_model.damping_ratio", self.damping_ratio, 0.0,
                                       5.0, unit=""),
            armature=check_range("servo_model.armature", self.armature, 0.0, 1.0,
                                  unit="kg m^2"),
            torque_limit=check_range("servo_model.torque_limit", self.torque_limit, 0.0,
                                      100.0, unit="N m"),
        )
