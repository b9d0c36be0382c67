"""The workspace study's settings: its grids, rays, operating box and tolerances."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from stewart.exceptions import InputError, plain


@dataclass(frozen=True)
class WorkspaceSettings:
    """What the workspace study computes and how finely.

    Attributes:
        tilt_extent: the (alpha, beta) grid spans ``[-tilt_extent, tilt_extent]`` [rad].
        tilt_points: grid points per tilt axis (odd keeps the home pose on the grid).
        translation_extent: the (x, y) grid spans ``[-e, e]`` about the centre [m].
        translation_points: grid points per translation axis.
        operating_box: half-width of the operating box ``|alpha|, |beta| <= b`` [rad].
        box_edge_points: exact samples per edge of the operating box, corners included.
        ray_directions: directions of the tilt and translation rays (full circle).
        tilt_ray_step: scan step along a tilt ray before bisection [rad].
        translation_ray_step: scan step along translation rays and the z rays [m].
        ray_tolerance_tilt: bisection tolerance on tilt rays [rad].
        ray_tolerance_translation: bisection tolerance on translation and z rays [m].
        max_tilt: tilt rays stop here if nothing fails before [rad].
        max_translation: translation and z rays stop here [m].
        check_base_contacts: also check cranks and rods against the base plate (on by
            default: the base plate sits ``base.axis_height`` below the servo axes).
        condition_limit: condition number above which a pose counts as ill-conditioned
            for the "well-conditioned" figures (classification ignores it).
    """

    tilt_extent: float = 0.6
    tilt_points: int = 41
    translation_extent: float = 0.06
    translation_points: int = 41
    operating_box: float = 0.2
    box_edge_points: int = 21
    ray_directions: int = 90
    tilt_ray_step: float = 0.02
    translation_ray_step: float = 0.002
    ray_tolerance_tilt: float = 1e-4
    ray_tolerance_translation: float = 1e-5
    max_tilt: float = 1.2
    max_translation: float = 0.15
    check_base_contacts: bool = True
    condition_limit: float = 100.0

    def __post_init__(self) -> None:
        def check(name: str, ok: bool, allowed: str) -> None:
            if not ok:
                raise InputError(f"WorkspaceSettings.{name} = {plain(getattr(self, name))}: "
                                 f"allowed {allowed}")

        def number(name: str, low: float, high: float) -> None:
            v = getattr(self, name)
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and \
                math.isfinite(v) and low < v <= high
            check(name, ok, f"a number in ({low:g}, {high:g}]")

        def count(name: str, low: int, high: int) -> None:
            v = getattr(self, name)
            check(name, isinstance(v, int) and not isinstance(v, bool) and low <= v <= high,
                  f"an integer in [{low}, {high}]")

        number("tilt_extent", 0.0, 1.5)
        count("tilt_points", 3, 401)
        number("translation_extent", 0.0, 0.5)
        count("translation_points", 3, 401)
        number("operating_box", 0.0, 1.0)
        count("box_edge_points", 2, 1001)
        count("ray_directions", 4, 3600)
        number("tilt_ray_step", 0.0, 0.5)
        number("translation_ray_step", 0.0, 0.1)
        number("ray_tolerance_tilt", 0.0, 0.1)
        number("ray_tolerance_translation", 0.0, 0.01)
        number("max_tilt", 0.0, 1.5)
        number("max_translation", 0.0, 1.0)
        number("condition_limit", 1.0, 1e12)
        check("check_base_contacts", isinstance(self.check_base_contacts, bool), "a bool")
        check("operating_box", self.operating_box * math.sqrt(2) < 1.5,
              "a box whose corners keep |tilt| < 1.5 rad")
        check("ray_tolerance_tilt", self.ray_tolerance_tilt < self.tilt_ray_step,
              "a tolerance smaller than tilt_ray_step")
        check("ray_tolerance_translation",
              self.ray_tolerance_translation < self.translation_ray_step,
              "a tolerance smaller than translation_ray_step")

    @classmethod
    def quick(cls, **changes: Any) -> WorkspaceSettings:
        """A coarse preset for tests (a few seconds)."""
        base = dict(tilt_points=15, translation_points=11, box_edge_points=5,
                    ray_directions=16, tilt_ray_step=0.05, translation_ray_step=0.005,
                    ray_tolerance_tilt=1e-3, ray_tolerance_translation=1e-4)
        base.update(changes)
        return cls(**base)
