"""Collision checks between the platform's bodies, with coal through Pinocchio.

:class:`CollisionChecker` checks the pairs of bodies that must not touch (rods, cranks,
servo bodies, the plate and the base plate of different legs) and lists the pairs it does
not check, with the reason. Used by the workspace study and available to any simulation.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from stewart.exceptions import InputError
from stewart.model import StewartModel

# ----------------------------------------------------------------------------------------
# Collisions

#: Pair categories checked by default, ``"<kind>-<kind>"`` with kinds ``rod``, ``crank``,
#: ``servo`` (servo body), ``plate``, ``base``; two leg bodies only of different legs.
DEFAULT_PAIR_CATEGORIES = ("rod-rod", "rod-crank", "rod-plate", "crank-plate", "rod-servo",
                           "crank-crank", "crank-servo", "servo-plate", "plate-base")
#: Pairs with the drawn base disc; off by default (see :class:`CollisionChecker`).
BASE_PAIR_CATEGORIES = ("rod-base", "crank-base")
_ALL_CATEGORIES = DEFAULT_PAIR_CATEGORIES + BASE_PAIR_CATEGORIES

_LINK_PATTERN = re.compile(r"^(rod|crank|cross)_(\d)$|^servo_(\d)_body$|^(plate|ball|base_link)$")


def _body_of(link: str) -> tuple[str, int | None]:
    """Kind and leg (1-6 or None) of a link of the generated URDF."""
    m = _LINK_PATTERN.match(link)
    if m is None:
        return "other", None
    if m.group(1):
        return m.group(1), int(m.group(2))
    if m.group(3):
        return "servo", int(m.group(3))
    return {"base_link": "base"}.get(m.group(4), m.group(4)), None


@dataclass(frozen=True)
class ExcludedPair:
    """A pair of collision geometries that is not checked, and why.

    Attributes:
        first, second: geometry object names.
        reason: why the pair is not checked.
    """

    first: str
    second: str
    reason: str


class CollisionChecker:
    """Collision checks between the platform's bodies that must not touch (coal via pin).

    Works on a private copy of ``sm.collision_model`` (the model's own geometry is left
    untouched) and holds its own Pinocchio data: one instance per thread.

    Checked categories (``categories``), always between different legs where both bodies
    belong to a leg: ``rod-rod``, ``rod-crank``, ``rod-plate``, ``crank-plate``,
    ``rod-servo`` (servo bodies), ``crank-crank``, ``crank-servo``, ``servo-plate``,
    ``plate-base``; optionally
    ``rod-base`` and ``crank-base`` (:data:`BASE_PAIR_CATEGORIES`). The URDF draws each
    servo body as a box centred on the servo axis on top of the base disc, so a crank
    tilted down by ~20 degrees dips into the drawn base: those pairs judge the drawing
    more than the hardware, and are off by default.

    Never checked: same-leg neighbours (the crank is mounted on its servo, the rod hangs
    from its crank through the cross), the universal-joint crosses (they sit inside the
    joints), the ball (payload resting on the plate), bodies fixed to each other (base and
    servo bodies), and every pair that already touches at the reference configuration
    (``q_reference``, default the home pose), since those touch by design.

    Args:
        sm: the platform model.
        categories: pair categories to check.
        q_reference: configuration (nq,) at which touching pairs are excluded.
        exclude_touching_at_reference: whether to exclude them (True by default).
    """

    def __init__(self, sm: StewartModel, categories: Iterable[str] = DEFAULT_PAIR_CATEGORIES,
                 q_reference: np.ndarray | None = None,
                 exclude_touching_at_reference: bool = True) -> None:
        cats = tuple(categories)
        unknown = sorted(set(cats) - set(_ALL_CATEGORIES))
        if unknown:
            raise InputError(f"unknown collision pair categories {unknown}; allowed: "
                             f"{', '.join(_ALL_CATEGORIES)}")
        self.stewart = sm
        self.categories = cats
        self.model = sm.model
        self.data = sm.model.createData()
        self.geometry_model = sm.collision_model.copy()
        gm = self.geometry_model
        gm.removeAllCollisionPairs()
        objects = list(gm.geometryObjects)
        links = [self.model.frames[g.parentFrame].name for g in objects]
        bodies = [_body_of(link) for link in links]
        candidates: list[tuple[int, int]] = []
        excluded: list[ExcludedPair] = []
        for a in range(len(objects)):
            for b in range(a + 1, len(objects)):
                verdict = self._verdict(bodies[a], bodies[b], objects[a].parentJoint,
                                        objects[b].parentJoint, cats)
                if verdict:
                    excluded.append(ExcludedPair(objects[a].name, objects[b].name, verdict))
                else:
                    candidates.append((a, b))
        for a, b in candidates:
            gm.addCollisionPair(pin.CollisionPair(a, b))
        self.geometry_data = pin.GeometryData(gm)
        if exclude_touching_at_reference:
            q_ref = sm.q_home if q_reference is None else np.asarray(q_reference, float)
            touching = self._colliding_indices(q_ref)
            if touching:
                keep = [k for k in range(len(candidates)) if k not in set(touching)]
                for k in touching:
                    a, b = candidates[k]
                    excluded.append(ExcludedPair(
                        objects[a].name, objects[b].name,
                        "touches at the reference (home) configuration by design"))
                gm.removeAllCollisionPairs()
                candidates = [candidates[k] for k in keep]
                for a, b in candidates:
                    gm.addCollisionPair(pin.CollisionPair(a, b))
                self.geometry_data = pin.GeometryData(gm)
        self._names = [(objects[a].name, objects[b].name) for a, b in candidates]
        self.excluded: tuple[ExcludedPair, ...] = tuple(excluded)

    @staticmethod
    def _verdict(body_a: tuple[str, int | None], body_b: tuple[str, int | None],
                 joint_a: int, joint_b: int, categories: tuple[str, ...]) -> str:
        """Why a pair is not checked ("" when it is checked)."""
        (kind_a, leg_a), (kind_b, leg_b) = body_a, body_b
        kinds = {kind_a, kind_b}
        if "ball" in kinds:
            return "the ball is the payload resting on the plate, not part of the mechanism"
        if "cross" in kinds:
            return "a universal-joint cross sits inside its joint"
        if "other" in kinds:
            return "a body the study does not know"
        if joint_a == joint_b:
            return "fixed to each other (same Pinocchio joint)"
        if leg_a is not None and leg_a == leg_b:
            return f"same-leg neighbours (leg {leg_a}: crank on its servo, rod on its crank)"
        order = {"rod": 0, "crank": 1, "servo": 2, "plate": 3, "base": 4}
        first, second = sorted((kind_a, kind_b), key=order.__getitem__)
        category = f"{first}-{second}"
        if category not in categories:
            if category in BASE_PAIR_CATEGORIES:
                return ("moving part vs the base plate (off: check_base_contacts is "
                        "False)")
            return f"category {category} is not checked"
        return ""

    @property
    def pairs(self) -> tuple[tuple[str, str], ...]:
        """Names of the checked geometry pairs."""
        return tuple(self._names)

    def _colliding_indices(self, q: np.ndarray) -> list[int]:
        gm, gd = self.geometry_model, self.geometry_data
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateGeometryPlacements(self.model, self.data, gm, gd)
        pin.computeCollisions(gm, gd, False)
        return [k for k, res in enumerate(gd.collisionResults) if res.isCollision()]

    def colliding_pairs(self, q: np.ndarray) -> list[tuple[str, str]]:
        """The checked pairs that intersect at configuration ``q`` (nq,)."""
        return [self._names[k] for k in self._colliding_indices(q)]

    def in_collision(self, q: np.ndarray) -> bool:
        """Whether any checked pair intersects at ``q`` (nq,) (stops at the first)."""
        gm, gd = self.geometry_model, self.geometry_data
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateGeometryPlacements(self.model, self.data, gm, gd)
        return bool(pin.computeCollisions(gm, gd, True))

    def min_distance(self, q: np.ndarray) -> tuple[float, tuple[str, str]]:
        """Smallest distance over the checked pairs at ``q`` [m] (negative: penetration)."""
        gm, gd = self.geometry_model, self.geometry_data
        pin.computeDistances(self.model, self.data, gm, gd, q)
        dist = [res.min_distance for res in gd.distanceResults]
        k = int(np.argmin(dist))
        return float(dist[k]), self._names[k]
