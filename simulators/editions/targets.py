"""Target trajectories of the 2021 families (SPEC.md 2.6), drawn anew for an edition.

2021's repetitions, kept as they are: 0-8 even, cubic splines through four random workspace points
(2021's are single cubic polynomials of t: scipy's not-a-knot spline through four points);
10-18 even, the path the oracle LQR takes from a random start to a distant random point; 20-29,
shapes shared by every robot: two full circles, two half circles, three rectangles, the letters L,
B and D, each traversed once at constant speed over the 2 s. Choices that SPEC.md leaves open
(documented in docs/bundle-format.md): spline knots at t = 0, 2/3, 4/3, 2 and the whole curve kept
inside the robot's workspace (redrawn otherwise); "distant" = at least the workspace's inscribed
radius apart; shapes centred on the origin (letters anywhere) inside the annulus every robot
reaches, with :data:`SHAPE_FILL` of its outer radius at most.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Final

import numpy as np

from simulators.bundle import FloatArray
from simulators.editions.formats import as_written
from simulators.editions.workspace import Workspace

__all__ = [
    "PATH_REPETITIONS",
    "REPETITIONS",
    "SHAPE_REPETITIONS",
    "SPLINE_REPETITIONS",
    "TargetError",
    "distant_pair",
    "shapes",
    "spline",
]

SPLINE_REPETITIONS: Final = (0, 2, 4, 6, 8)
PATH_REPETITIONS: Final = (10, 12, 14, 16, 18)
SHAPE_REPETITIONS: Final = tuple(range(20, 30))
REPETITIONS: Final = (*SPLINE_REPETITIONS, *PATH_REPETITIONS, *SHAPE_REPETITIONS)
SHAPES: Final = (
    "circle", "circle", "half circle", "half circle",
    "rectangle", "rectangle", "rectangle", "letter L", "letter B", "letter D",
)  # fmt: skip
SPLINE_KNOTS: Final = 4
MAX_ATTEMPTS: Final = 1000
SHAPE_FILL: Final = 0.95
#: shapes keep this far (a fraction of the outer radius) outside the hole every robot has
HOLE_MARGIN: Final = 0.1
DENSE: Final = 4000


class TargetError(RuntimeError):
    """No target of the family fits the workspace (after :data:`MAX_ATTEMPTS` draws)."""


def spline(rs: np.random.RandomState, space: Workspace, times: FloatArray) -> FloatArray:
    """A cubic spline through four random workspace points at equally spaced knots."""
    from scipy.interpolate import CubicSpline

    knots = np.linspace(float(times[0]), float(times[-1]), SPLINE_KNOTS)
    for _ in range(MAX_ATTEMPTS):
        points = np.array([space.sample(rs) for _ in range(SPLINE_KNOTS)])
        curve = as_written(CubicSpline(knots, points)(times))
        if space.contains(curve):
            return curve
    raise TargetError("no spline through random points stays inside the workspace")


def distant_pair(rs: np.random.RandomState, space: Workspace) -> tuple[FloatArray, FloatArray]:
    """A random start and a random goal at least the workspace's inscribed radius apart."""
    for _ in range(MAX_ATTEMPTS):
        start, goal = space.sample(rs), space.sample(rs)
        if math.dist(start, goal) >= space.radius:
            return start, goal
    raise TargetError("no two random workspace points are far enough apart")


def _constant_speed(path: FloatArray, n_points: int) -> FloatArray:
    """``n_points`` points along a dense polyline, equally spaced by arc length (ends included)."""
    steps = np.hypot(*np.diff(path, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    s = np.linspace(0.0, arc[-1], n_points)
    return np.column_stack([np.interp(s, arc, path[:, 0]), np.interp(s, arc, path[:, 1])])


def _arc(cx: float, cy: float, rx: float, ry: float, a0: float, a1: float) -> FloatArray:
    t = np.linspace(a0, a1, DENSE)
    return np.column_stack([cx + rx * np.cos(t), cy + ry * np.sin(t)])


def _segment(a: Sequence[float], b: Sequence[float]) -> FloatArray:
    t = np.linspace(0.0, 1.0, DENSE)[:, None]
    return (1 - t) * np.asarray(a, dtype=np.float64) + t * np.asarray(b, dtype=np.float64)


def _letter(name: str, w: float, h: float) -> FloatArray:
    """One continuous stroke of the letter in the box [0, w] x [0, h]."""
    if name == "L":  # top left, down, right
        return np.vstack([_segment((0, h), (0, 0)), _segment((0, 0), (w, 0))])
    if name == "B":  # bottom left, up, the upper bump back to the middle, the lower bump
        r = h / 4
        return np.vstack(
            [
                _segment((0, 0), (0, h)),
                _segment((0, h), (w - r, h)),
                _arc(w - r, 3 * r, r, r, math.pi / 2, -math.pi / 2),
                _segment((w - r, 2 * r), (0, 2 * r)),
                _segment((0, 2 * r), (w - r, 2 * r)),
                _arc(w - r, r, r, r, math.pi / 2, -math.pi / 2),
                _segment((w - r, 0), (0, 0)),
            ]
        )
    if name == "D":  # bottom left, up, the bowl back down
        return np.vstack(
            [_segment((0, 0), (0, h)), _arc(0, h / 2, w, h / 2, math.pi / 2, -math.pi / 2)]
        )
    raise ValueError(f"no stroke for the letter {name!r}")


def _shape_path(rs: np.random.RandomState, shape: str, space: Workspace) -> FloatArray:
    outer, hole = SHAPE_FILL * space.outer, space.inner + HOLE_MARGIN * space.outer
    if shape in ("circle", "half circle"):
        radius = rs.uniform(max(hole, 0.75 * outer), outer)
        start = rs.uniform(0.0, 2 * math.pi)
        turn = (2 * math.pi if shape == "circle" else math.pi) * float(rs.choice([-1, 1]))
        return _arc(0.0, 0.0, radius, radius, start, start + turn)
    if shape == "rectangle":
        a, b = rs.uniform(max(hole, 0.4 * outer), 0.75 * outer, 2)
        scale = min(1.0, outer / math.hypot(a, b))
        a, b = a * scale, b * scale
        corners = [(a, b), (-a, b), (-a, -b), (a, -b), (a, b)]
        if rs.choice([-1, 1]) < 0:
            corners.reverse()
        return np.vstack([_segment(p, q) for p, q in itertools.pairwise(corners)])
    letter = shape.removeprefix("letter ")
    h = rs.uniform(1.0, 1.3) * outer
    stroke = _letter(letter, rs.uniform(0.35, 0.55) * h, h)
    size = stroke.max(axis=0) - stroke.min(axis=0)
    for _ in range(MAX_ATTEMPTS):
        corner = rs.uniform(-outer, outer, 2) - size / 2
        placed = stroke - stroke.min(axis=0) + corner
        r = np.hypot(placed[:, 0], placed[:, 1])
        if (r <= outer).all() and (r >= hole).all():
            fitted: FloatArray = placed
            return fitted
        stroke = stroke * 0.99  # shrink slowly until the letter fits
        size = size * 0.99
    raise TargetError(f"the letter {letter} does not fit the common workspace")


def shapes(rs: np.random.RandomState, space: Workspace, n_points: int) -> tuple[FloatArray, ...]:
    """The ten shared shape targets (repetitions 20-29), rounded like a target file."""
    return tuple(
        as_written(_constant_speed(_shape_path(rs, shape, space), n_points)) for shape in SHAPES
    )
