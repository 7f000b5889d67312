"""Forward kinematics and the observation vector a controller sees (SPEC.md 2.5).

The observation at ``t_k`` is computed from the exact joint state: the Cartesian points from the end
effector inwards, then their exact time derivatives in the same order, i.e. the robot's
``observation_columns`` (``X, Y, X1, Y1, [X2, Y2,] dX, dY, dX1, dY1[, dX2, dY2]``). No noise.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from simulators.bundle import FloatArray, RoboSystem

__all__ = ["observation", "observer_for"]

Observe = Callable[[FloatArray], FloatArray]


def _prismatic2(system: RoboSystem) -> Observe:
    L1, L2 = system.lengths

    def observe(x: FloatArray) -> FloatArray:
        q1, q2, dq1, dq2 = x.tolist()
        y = L1 + q1
        return np.array([L2 + q2, y, 0.0, y, dq2, dq1, 0.0, dq1])

    return observe


def _rotational2(system: RoboSystem) -> Observe:
    L1, L2 = system.lengths
    cos, sin = math.cos, math.sin

    def observe(x: FloatArray) -> FloatArray:
        q1, q2, dq1, dq2 = x.tolist()
        c1, s1, c12, s12 = cos(q1), sin(q1), cos(q1 + q2), sin(q1 + q2)
        x1, y1 = L1 * c1, L1 * s1
        dx1, dy1 = -L1 * s1 * dq1, L1 * c1 * dq1
        w12 = dq1 + dq2
        return np.array(
            [
                x1 + L2 * c12,
                y1 + L2 * s12,
                x1,
                y1,
                dx1 - L2 * s12 * w12,
                dy1 + L2 * c12 * w12,
                dx1,
                dy1,
            ]
        )

    return observe


def _rotational3(system: RoboSystem) -> Observe:
    L1, L2, L3 = system.lengths
    cos, sin = math.cos, math.sin

    def observe(x: FloatArray) -> FloatArray:
        q1, q2, q3, dq1, dq2, dq3 = x.tolist()
        s1, c1, s2, c2, s3, c3 = sin(q1), cos(q1), sin(q2), cos(q2), sin(q3), cos(q3)
        x1, y1 = L1 * s1, L1 * c1
        x2, y2 = x1 + L2 * s2, y1 + L2 * c2
        x3, y3 = x2 + L3 * s3, y2 + L3 * c3
        dx1, dy1 = L1 * c1 * dq1, -L1 * s1 * dq1
        dx2, dy2 = dx1 + L2 * c2 * dq2, dy1 - L2 * s2 * dq2
        dx3, dy3 = dx2 + L3 * c3 * dq3, dy2 - L3 * s3 * dq3
        return np.array([x3, y3, x2, y2, x1, y1, dx3, dy3, dx2, dy2, dx1, dy1])

    return observe


_OBSERVERS: dict[str, Callable[[RoboSystem], Observe]] = {
    "Prismatic2": _prismatic2,
    "Rotational2": _rotational2,
    "Rotational3": _rotational3,
}


def observer_for(system: RoboSystem) -> Observe:
    """``observe(x) -> observation`` for a robot; ``x = (q, dq)``, result in ``observation_columns`` order."""
    try:
        return _OBSERVERS[system.kind](system)
    except KeyError:
        raise ValueError(f"{system.name}: unknown robot kind {system.kind!r}") from None


def observation(system: RoboSystem, x: FloatArray) -> FloatArray:
    """The observation vector of ``system`` in joint state ``x`` (one-off convenience)."""
    return observer_for(system)(x)
