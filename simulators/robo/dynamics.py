"""Equations of motion of the three ROBO arm kinds, as the 2021 reference implements them (SPEC.md 2.2-2.3).

A model turns a robot's parameters into the right-hand side ``f(t, x)`` of ``x' = f(t, x)`` for a
constant generalised force ``tau`` (the control is held over each 0.01 s step), with the state
``x = (q, dq)``. ``q'' `` comes from a linear solve of ``M(q)`` (as the reference does, not an explicit
inverse): :func:`solve` is the LAPACK ``gesv`` gufunc that ``np.linalg.solve`` calls for a vector
right-hand side, without that function's Python wrapper (about 6 us per call, a third of a
right-hand side) -- the same call with the same operands, so the same bits (tested).

The prismatic joint limits are reproduced with the reference's side effect: when a joint sits at or
beyond its limit and moves outward, ``0`` is written into the velocity slot **of the array the solver
passed in**. With LSODA that array is the integrator's own work vector, so the write leaks into the
integrator state (an approximately inelastic stop). The right-hand side therefore mutates its ``x``
argument on purpose; callers must hand the solver a private copy of the state.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np
from numpy.linalg import _umath_linalg

from simulators.bundle import FloatArray, RoboSystem

__all__ = ["FORCE_SCALE", "Rhs", "generalised_force", "model_for", "solve"]

#: ``f(t, x) -> dx/dt``; may modify ``x`` in place (prismatic joint limits, see the module docstring).
Rhs = Callable[[float, FloatArray], FloatArray]

FORCE_SCALE = 1000.0
FORCE_LIMIT = 1e4


_INF = math.inf
_FLOAT_MAX = float(np.finfo(np.float64).max)  # what nan_to_num puts for +inf
_gesv = _umath_linalg.solve1


def solve(M: FloatArray, b: FloatArray) -> FloatArray:
    """``np.linalg.solve(M, b)`` for a float64 matrix and vector, bit for bit, without the wrapper.

    Both operands must be float64 (the gufunc then runs the ``dd->d`` loop ``np.linalg.solve``
    requests). A singular ``M`` gives NaN (and numpy's invalid-value flag) instead of
    ``LinAlgError``; the episode reports the resulting non-finite state as a divergence.
    """
    x: FloatArray = _gesv(M, b)
    return x


def generalised_force(system: RoboSystem, u: FloatArray) -> FloatArray:
    """``tau = clip(1000 * nan_to_num(A @ u), -1e4, 1e4)``: the control interface of SPEC.md 2.2.

    ``u`` is the control as received; NaN entries of ``A @ u`` become 0 and infinities are clipped,
    exactly as in the reference (the control *cost* still sees the raw ``u``). ``A @ u`` is numpy's;
    the elementwise rest is done on Python floats with the same IEEE operations, which is ~20x
    cheaper than the three numpy calls on a 2- or 3-vector (tested equal to the numpy formula).
    """
    if all(map(math.isfinite, u.tolist())):
        mapped = (system.interface_matrix @ u).tolist()
    else:  # inf - inf and 0 * inf are NaN (then 0), quietly as in the reference's nan_to_num
        with np.errstate(invalid="ignore", over="ignore"):
            mapped = (system.interface_matrix @ u).tolist()
    forces = []
    for v in mapped:
        if v != v:  # NaN
            v = 0.0
        elif v in (_INF, -_INF):
            v = _FLOAT_MAX if v > 0 else -_FLOAT_MAX
        v = FORCE_SCALE * v  # may overflow to +-inf, clipped next
        forces.append(v if -FORCE_LIMIT <= v <= FORCE_LIMIT else math.copysign(FORCE_LIMIT, v))
    return np.array(forces)


class ArmModel(ABC):
    """A robot's dynamics: :meth:`rhs` binds a constant force ``tau`` for one control step."""

    def __init__(self, system: RoboSystem) -> None:
        self.system = system
        self.q = system.num_joints
        self.g = system.gravity
        self.friction = system.friction
        self.lengths = system.lengths
        self.masses = system.masses
        self.inertias = system.inertias
        self.masslocs = system.masslocs

    @abstractmethod
    def rhs(self, tau: FloatArray) -> Rhs:
        """The right-hand side for the generalised force ``tau`` (shape ``(q,)``) held constant."""


class Prismatic2Model(ArmModel):
    """Two prismatic joints (vertical, then horizontal); M = diag(m1+m2, m2), gravity on joint 1.

    Joint limits bound the total extension ``L_i + q_i`` to ``[-l_i, l_i]``; see the module docstring.
    """

    def __init__(self, system: RoboSystem) -> None:
        super().__init__(system)
        m1, m2 = self.masses
        self.M = np.array([[m1 + m2, 0.0], [0.0, m2]])
        self.N = np.array([self.g * (m1 + m2), 0.0])
        if system.joint_limits is None:
            raise ValueError(f"{system.name}: a Prismatic2 robot needs joint_limits")
        self.limits = system.joint_limits

    def rhs(self, tau: FloatArray) -> Rhs:
        M, friction = self.M, self.friction
        n1, n2 = float(self.N[0]), float(self.N[1])
        (L1, L2), (l1, l2) = self.lengths, self.limits
        t1, t2 = float(tau[0]), float(tau[1])
        array = np.array

        def f(t: float, x: FloatArray) -> FloatArray:
            q1, q2, v1, v2 = x.tolist()
            a1, a2 = solve(M, array([t1 - friction * v1 - n1, t2 - friction * v2 - n2])).tolist()
            # The reference's position derivative is a view of x[2:]: zeroing it zeroes the
            # solver's state (SPEC.md 2.3). The acceleration is left unchanged.
            e1, e2 = L1 + q1, L2 + q2
            if (e1 >= l1 and v1 > 0) or (e1 <= -l1 and v1 < 0):
                x[2] = v1 = 0.0
            if (e2 >= l2 and v2 > 0) or (e2 <= -l2 and v2 < 0):
                x[3] = v2 = 0.0
            return array([v1, v2, a1, a2])

        return f


class Rotational2Model(ArmModel):
    """Planar two-link arm with relative angles from +X (Murray-Li-Sastry form) and viscous friction."""

    def __init__(self, system: RoboSystem) -> None:
        super().__init__(system)
        (m1, m2), (I1, I2), (r1, r2) = self.masses, self.inertias, self.masslocs
        L1 = self.lengths[0]
        self.alpha = I1 + I2 + m1 * r1**2 + m2 * (L1**2 + r2**2)
        self.beta = m2 * L1 * r2
        self.delta = I2 + m2 * r2**2
        self.grav1 = (m1 * self.g * r1, m2 * self.g, r2, L1)
        self.grav2 = m2 * self.g * r2

    def rhs(self, tau: FloatArray) -> Rhs:
        alpha, beta, delta, friction = self.alpha, self.beta, self.delta, self.friction
        m1gr1, m2g, r2, L1 = self.grav1
        m2gr2 = self.grav2
        t1, t2 = float(tau[0]), float(tau[1])
        cos, sin, array = math.cos, math.sin, np.array

        def f(t: float, x: FloatArray) -> FloatArray:
            q1, q2, dq1, dq2 = x.tolist()
            c1, c2, s2, c12 = cos(q1), cos(q2), sin(q2), cos(q1 + q2)
            m12 = delta + beta * c2
            M = array([[alpha + 2 * beta * c2, m12], [m12, delta]])
            # C q' + N with N = gravity + friction * q'
            cq1 = -beta * s2 * dq2 * dq1 + -beta * s2 * (dq1 + dq2) * dq2
            cq2 = beta * s2 * dq1 * dq1
            n1 = m1gr1 * c1 + m2g * (r2 * c12 + L1 * c1) + friction * dq1
            n2 = m2gr2 * c12 + friction * dq2
            a1, a2 = solve(M, array([t1 - cq1 - n1, t2 - cq2 - n2])).tolist()
            return array([dq1, dq2, a1, a2])

        return f


class Rotational3Model(ArmModel):
    """Planar three-link arm with absolute angles from vertical (+Y), clockwise-positive."""

    def __init__(self, system: RoboSystem) -> None:
        super().__init__(system)
        (m1, m2, m3), (I1, I2, I3), (r1, r2, r3) = self.masses, self.inertias, self.masslocs
        L1, L2 = self.lengths[0], self.lengths[1]
        self.a11 = m1 * r1**2 + I1 + (m2 + m3) * L1**2
        self.a12 = (m2 * r2 + m3 * L2) * L1
        self.a13 = m3 * r3 * L1
        self.a22 = m2 * r2**2 + I2 + m3 * L2**2
        self.a23 = m3 * r3 * L2
        self.a33 = m3 * r3**2 + I3
        self.gravity_gains = (
            (m1 * r1 + (m2 + m3) * L1) * self.g,
            (m2 * r2 + m3 * L2) * self.g,
            m3 * r3 * self.g,
        )

    def rhs(self, tau: FloatArray) -> Rhs:
        a11, a12, a13, a22, a23, a33 = self.a11, self.a12, self.a13, self.a22, self.a23, self.a33
        g1, g2, g3 = self.gravity_gains
        friction = self.friction
        t1, t2, t3 = float(tau[0]), float(tau[1]), float(tau[2])
        cos, sin, array = math.cos, math.sin, np.array

        def f(t: float, x: FloatArray) -> FloatArray:
            q1, q2, q3, dq1, dq2, dq3 = x.tolist()
            d21, d31, d32 = q2 - q1, q3 - q1, q3 - q2
            c21, c31, c32 = cos(d21), cos(d31), cos(d32)
            s21, s31, s32 = sin(d21), sin(d31), sin(d32)
            m12, m13, m23 = a12 * c21, a13 * c31, a23 * c32
            M = array([[a11, m12, m13], [m12, a22, m23], [m13, m23, a33]])
            b1 = t1 + (a12 * s21 * dq2**2 + a13 * s31 * dq3**2) + g1 * sin(q1) - friction * dq1
            b2 = t2 + (-a12 * s21 * dq1**2 + a23 * s32 * dq3**2) + g2 * sin(q2) - friction * dq2
            b3 = t3 + (-a13 * s31 * dq1**2 - a23 * s32 * dq2**2) + g3 * sin(q3) - friction * dq3
            a1, a2, a3 = solve(M, array([b1, b2, b3])).tolist()
            return array([dq1, dq2, dq3, a1, a2, a3])

        return f


_MODELS: dict[str, type[ArmModel]] = {
    "Prismatic2": Prismatic2Model,
    "Rotational2": Rotational2Model,
    "Rotational3": Rotational3Model,
}


def model_for(system: RoboSystem) -> ArmModel:
    """The dynamics model of a robot of any of the three kinds."""
    try:
        cls = _MODELS[system.kind]
    except KeyError:
        raise ValueError(f"{system.name}: unknown robot kind {system.kind!r}") from None
    if system.num_joints != (3 if system.kind == "Rotational3" else 2):
        raise ValueError(f"{system.name}: a {system.kind} robot has the wrong number of joints")
    return cls(system)
