"""Where a robot's end effector can go, random points in it, and the seeded inverse kinematics.

Workspaces (from the kinematics of SPEC.md 2.5): a Prismatic2 robot reaches the box
``|x| <= l2, |y| <= l1`` (its joint limits); a rotational arm the annulus between its inner radius
(``|L1 - L2|``, or ``max(0, 2 max L - sum L)`` for three links) and ``sum L``.

Inverse kinematics (SPEC.md 2.6): the robot starts at rest with its end effector on the target's
first point. 2021 seeded the choice per trajectory (``ik_seed`` drawn with ``randint(2^32 - 1)``
after seeding with ``sysid * 199933 + repetition * 993319``, then numpy re-seeded with it):
Prismatic2 is unique; Rotational2 takes the elbow sign ``choice([-1, 1])`` and ``q1`` as the angle of
the elbow point (this reproduces 2021's ``initial_states.csv``, tested); Rotational3 samples the first
absolute angle uniformly within its feasible range, then the elbow sign. SPEC.md does not say how
2021 drew that angle and 2021's values cannot be regenerated from it, so the Rotational3 draw here
is this module's own (documented in docs/bundle-format.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

from simulators.bundle import FloatArray, RoboSystem
from simulators.editions.seeds import DRAWN_SEED_HIGH, ROBO_TRAJECTORY, item_seed, rng
from simulators.robo.kinematics import observation

__all__ = ["IKError", "Workspace", "common_workspace", "ik_seed", "inverse_kinematics", "workspace"]

#: random points stay this fraction of the workspace's size inside its edges
POINT_MARGIN: Final = 0.1
IK_TOLERANCE: Final = 1e-9


class IKError(ValueError):
    """The point is outside the robot's reach."""


@dataclass(frozen=True)
class Workspace:
    """A box (``half_width``, ``half_height``) or an annulus (``inner``, ``outer`` radius)."""

    kind: str  # "box" or "annulus"
    half_width: float = 0.0
    half_height: float = 0.0
    inner: float = 0.0
    outer: float = 0.0

    @property
    def radius(self) -> float:
        """The largest distance from the origin in every direction (inscribed outer radius)."""
        return min(self.half_width, self.half_height) if self.kind == "box" else self.outer

    @property
    def hole(self) -> float:
        """The radius around the origin the end effector cannot reach."""
        return 0.0 if self.kind == "box" else self.inner

    def contains(self, points: FloatArray, margin: float = 0.0) -> bool:
        """Whether every point (rows of ``points``) lies inside, ``margin`` (a fraction) from the edges."""
        pts = np.atleast_2d(points)
        if self.kind == "box":
            return bool(
                (np.abs(pts[:, 0]) <= self.half_width * (1 - margin)).all()
                and (np.abs(pts[:, 1]) <= self.half_height * (1 - margin)).all()
            )
        span = self.outer - self.inner
        r = np.hypot(pts[:, 0], pts[:, 1])
        return bool(
            (r <= self.outer - margin * span).all() and (r >= self.inner + margin * span).all()
        )

    def sample(self, rs: np.random.RandomState, margin: float = POINT_MARGIN) -> FloatArray:
        """A point drawn uniformly (by area) from the workspace shrunk by ``margin``."""
        if self.kind == "box":
            w, h = self.half_width * (1 - margin), self.half_height * (1 - margin)
            return np.array([rs.uniform(-w, w), rs.uniform(-h, h)])
        span = self.outer - self.inner
        lo, hi = self.inner + margin * span, self.outer - margin * span
        r = math.sqrt(rs.uniform(lo * lo, hi * hi))
        angle = rs.uniform(0.0, 2 * math.pi)
        return np.array([r * math.cos(angle), r * math.sin(angle)])


def workspace(system: RoboSystem) -> Workspace:
    if system.kind == "Prismatic2":
        limits = system.joint_limits or (2 * system.lengths[0], 2 * system.lengths[1])
        return Workspace("box", half_width=limits[1], half_height=limits[0])
    lengths = system.lengths
    total = sum(lengths)
    inner = (
        abs(lengths[0] - lengths[1]) if len(lengths) == 2 else max(0.0, 2 * max(lengths) - total)
    )
    return Workspace("annulus", inner=inner, outer=total)


def common_workspace(systems: Sequence[RoboSystem]) -> Workspace:
    """The annulus every robot reaches: the smallest outer radius and the largest hole."""
    spaces = [workspace(s) for s in systems]
    return Workspace(
        "annulus", inner=max(w.hole for w in spaces), outer=min(w.radius for w in spaces)
    )


def ik_seed(offset: int, sysid: int, repetition: int) -> int:
    """2021's per-trajectory IK seed (``initial_states.csv`` column ``ik_seed``) plus an offset."""
    return int(rng(item_seed(offset, sysid, repetition, ROBO_TRAJECTORY)).randint(DRAWN_SEED_HIGH))


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def inverse_kinematics(
    system: RoboSystem, point: Sequence[float] | FloatArray, seed: int
) -> FloatArray:
    """The joint state ``(q, 0)`` at rest with the end effector exactly on ``point``."""
    x, y = float(point[0]), float(point[1])
    rs = rng(seed)
    if system.kind == "Prismatic2":
        l1, l2 = system.lengths
        q = [y - l1, x - l2]
    elif system.kind == "Rotational2":
        q = _two_link_relative(system.lengths, x, y, int(rs.choice([-1, 1])))
    elif system.kind == "Rotational3":
        q = _three_link_absolute(system.lengths, x, y, rs)
    else:
        raise ValueError(f"{system.name}: unknown robot kind {system.kind!r}")
    state = np.array([*q, *([0.0] * len(q))])
    reached = observation(system, state)[:2]
    if not np.allclose(reached, (x, y), rtol=0.0, atol=IK_TOLERANCE):
        raise IKError(f"{system.name}: inverse kinematics missed ({x}, {y}): reached {reached}")
    return state


def _two_link_relative(lengths: Sequence[float], x: float, y: float, sign: int) -> list[float]:
    l1, l2 = lengths
    cos_q2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if not -1.0 <= cos_q2 <= 1.0:
        raise IKError(f"({x}, {y}) is out of reach of links {l1}, {l2}")
    q2 = sign * math.acos(cos_q2)
    q1 = math.atan2(y, x) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
    elbow = (l1 * math.cos(q1), l1 * math.sin(q1))
    return [math.atan2(elbow[1], elbow[0]), q2]


def _three_link_absolute(
    lengths: Sequence[float], x: float, y: float, rs: np.random.RandomState
) -> list[float]:
    """First absolute angle uniform over the angles from which links 2-3 can still reach the
    point (one or two intervals around the point's direction), then the elbow sign."""
    l1, l2, l3 = lengths
    rho = math.hypot(x, y)
    if rho == 0.0:
        raise IKError("the origin has no inverse kinematics direction")
    direction = math.atan2(x, y)  # absolute angles are measured from +Y, clockwise
    far = (rho * rho + l1 * l1 - (l2 + l3) ** 2) / (2 * l1 * rho)  # cos(q1 - direction) >= far
    near = (rho * rho + l1 * l1 - (l2 - l3) ** 2) / (2 * l1 * rho)  # ... <= near
    if far > 1.0 or near < -1.0:
        raise IKError(f"({x}, {y}) is out of reach of links {lengths}")
    widest = math.acos(max(-1.0, far))
    narrowest = math.acos(min(1.0, near))
    width = widest - narrowest
    offset = rs.uniform(0.0, 2 * width)
    q1 = direction + (narrowest + offset if offset < width else -(narrowest + offset - width))
    bx, by = x - l1 * math.sin(q1), y - l1 * math.cos(q1)
    d = math.hypot(bx, by)
    cos_b = max(-1.0, min(1.0, (d * d + l2 * l2 - l3 * l3) / (2 * l2 * d)))
    q2 = math.atan2(bx, by) + int(rs.choice([-1, 1])) * math.acos(cos_b)
    ex, ey = l1 * math.sin(q1) + l2 * math.sin(q2), l1 * math.cos(q1) + l2 * math.cos(q2)
    q3 = math.atan2(x - ex, y - ey)
    return [_wrap(q1), _wrap(q2), q3]
