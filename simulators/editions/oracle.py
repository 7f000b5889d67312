"""The ROBO oracle of SPEC.md 2.11: an LQR on the end effector, turned into forces by the true model.

The end effector is treated as a 2-D double integrator (state: position and velocity error); its
LQR gain ``F`` comes from the continuous-time Riccati equation with ``Q = diag(10, 10, 1, 1)`` and
``R = 0.01 I``. At step k the desired Cartesian acceleration is ``a = -F (e - r)``, with ``e`` the
exact end-effector position and velocity and ``r`` the reference; the generalised force is
``N + C qdot + M J^T a`` (Jacobian transpose, not inverse) and the control
``u = lstsq(A, force) / 1000``.

Two references are used, both as 2021 did (checked against the 2021 files, see the tests):

* tracking a target trajectory (the ``lqr`` baseline): ``r = (T_{k+1}, (T_{k+2} - T_k) / 0.02)``
  with the last target point repeated once at the end;
* driving to a fixed point ``P`` (the training trajectories and the "oracle path" targets):
  ``r = (P, 0)``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

import numpy as np

from simulators.bundle import Baselines, FloatArray, RoboSystem, RoboTrack, RoboTrajectory
from simulators.robo.dynamics import FORCE_SCALE
from simulators.robo.episode import Episode
from simulators.robo.kinematics import observer_for

__all__ = [
    "PLACEHOLDER_BASELINES",
    "REFERENCE_SPAN",
    "Oracle",
    "Run",
    "drive_to_point",
    "lqr_gain",
    "track_target",
    "zero_input",
]

#: LQR weights of SPEC.md 2.11: position error 10, velocity error 1, acceleration 0.01
STATE_WEIGHTS: Final = (10.0, 10.0, 1.0, 1.0)
CONTROL_WEIGHT: Final = 0.01
#: t_{k+2} - t_k on the 2021 grid: the central difference of the target's velocity
REFERENCE_SPAN: Final = 0.02
#: what an :class:`Episode` needs to compute a loss before the real baselines exist
PLACEHOLDER_BASELINES: Final = Baselines(lqr_dev2=1.0, lqr_ctrl2=1.0, zero_dev2=2.0)

#: ``terms(x) -> (M, C qdot + N, J)``: mass matrix, bias force and end-effector Jacobian at x
ArmTerms = Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray]]


@functools.cache
def lqr_gain() -> FloatArray:
    """``F = R^-1 B^T P`` (2 x 4) of the end-effector double integrator."""
    from scipy.linalg import solve_continuous_are

    a = np.zeros((4, 4))
    a[0, 2] = a[1, 3] = 1.0
    b = np.zeros((4, 2))
    b[2, 0] = b[3, 1] = 1.0
    q = np.diag(STATE_WEIGHTS)
    r = CONTROL_WEIGHT * np.eye(2)
    p = solve_continuous_are(a, b, q, r)
    gain: FloatArray = np.linalg.inv(r) @ b.T @ p
    gain.setflags(write=False)
    return gain


def _prismatic2(system: RoboSystem) -> ArmTerms:
    m1, m2 = system.masses
    g = system.gravity
    mass = np.diag([m1 + m2, m2])
    bias = np.array([g * (m1 + m2), 0.0])
    jacobian = np.array([[0.0, 1.0], [1.0, 0.0]])  # (X, Y) = (L2 + q2, L1 + q1)

    def terms(x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        return mass, bias + system.friction * x[2:], jacobian

    return terms


def _rotational2(system: RoboSystem) -> ArmTerms:
    (m1, m2), (i1, i2), (r1, r2) = system.masses, system.inertias, system.masslocs
    l1, l2 = system.lengths
    g, friction = system.gravity, system.friction
    alpha = i1 + i2 + m1 * r1**2 + m2 * (l1**2 + r2**2)
    beta = m2 * l1 * r2
    delta = i2 + m2 * r2**2

    def terms(x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        q1, q2, d1, d2 = x.tolist()
        c1, s1, c2, s2 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2)
        c12, s12 = math.cos(q1 + q2), math.sin(q1 + q2)
        mass = np.array([[alpha + 2 * beta * c2, delta + beta * c2], [delta + beta * c2, delta]])
        coriolis = np.array([[-beta * s2 * d2, -beta * s2 * (d1 + d2)], [beta * s2 * d1, 0.0]])
        gravity = np.array([m1 * g * r1 * c1 + m2 * g * (r2 * c12 + l1 * c1), m2 * g * r2 * c12])
        bias = gravity + friction * x[2:] + coriolis @ x[2:]
        jacobian = np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])
        return mass, bias, jacobian

    return terms


def _rotational3(system: RoboSystem) -> ArmTerms:
    (m1, m2, m3), (i1, i2, i3), (r1, r2, r3) = system.masses, system.inertias, system.masslocs
    l1, l2, l3 = system.lengths
    g, friction = system.gravity, system.friction
    a11 = m1 * r1**2 + i1 + (m2 + m3) * l1**2
    a12 = (m2 * r2 + m3 * l2) * l1
    a13 = m3 * r3 * l1
    a22 = m2 * r2**2 + i2 + m3 * l2**2
    a23 = m3 * r3 * l2
    a33 = m3 * r3**2 + i3
    g1, g2, g3 = (m1 * r1 + (m2 + m3) * l1) * g, (m2 * r2 + m3 * l2) * g, m3 * r3 * g

    def terms(x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        q1, q2, q3, d1, d2, d3 = x.tolist()
        d21, d31, d32 = q2 - q1, q3 - q1, q3 - q2
        c21, c31, c32 = math.cos(d21), math.cos(d31), math.cos(d32)
        s21, s31, s32 = math.sin(d21), math.sin(d31), math.sin(d32)
        mass = np.array(
            [[a11, a12 * c21, a13 * c31], [a12 * c21, a22, a23 * c32], [a13 * c31, a23 * c32, a33]]
        )
        coriolis = np.array(
            [
                [0.0, -a12 * s21 * d2, -a13 * s31 * d3],
                [a12 * s21 * d1, 0.0, -a23 * s32 * d3],
                [a13 * s31 * d1, a23 * s32 * d2, 0.0],
            ]
        )
        gravity = -np.array([g1 * math.sin(q1), g2 * math.sin(q2), g3 * math.sin(q3)])
        bias = gravity + friction * x[3:] + coriolis @ x[3:]
        jacobian = np.array(
            [
                [l1 * math.cos(q1), l2 * math.cos(q2), l3 * math.cos(q3)],
                [-l1 * math.sin(q1), -l2 * math.sin(q2), -l3 * math.sin(q3)],
            ]
        )
        return mass, bias, jacobian

    return terms


_TERMS: dict[str, Callable[[RoboSystem], ArmTerms]] = {
    "Prismatic2": _prismatic2,
    "Rotational2": _rotational2,
    "Rotational3": _rotational3,
}


class Oracle:
    """The oracle controller of one robot: ``control(x, position_ref, velocity_ref) -> u``."""

    def __init__(self, system: RoboSystem) -> None:
        self.system = system
        self._terms = _TERMS[system.kind](system)
        self._observe = observer_for(system)
        self._gain = lqr_gain()
        q = system.num_joints
        self._velocity = slice(2 * q, 2 * q + 2)

    def control(
        self, x: FloatArray, position_ref: FloatArray, velocity_ref: FloatArray
    ) -> FloatArray:
        """The control for joint state ``x`` (exact) towards the reference."""
        full = self._observe(x)  # the true end effector, whatever the edition lets participants see
        error = np.concatenate([full[:2], full[self._velocity]]) - np.concatenate(
            [position_ref, velocity_ref]
        )
        acceleration = -self._gain @ error
        mass, bias, jacobian = self._terms(x)
        force = bias + mass @ jacobian.T @ acceleration
        u: FloatArray = np.linalg.lstsq(self.system.interface_matrix, force, rcond=None)[0]
        return u / FORCE_SCALE


def tracking_references(target: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(positions, velocities)`` the tracking oracle aims at at steps 0..n-1 (module docstring)."""
    extended = np.vstack([target, target[-1:]])
    return extended[1:-1], (extended[2:] - extended[:-2]) / REFERENCE_SPAN


@dataclass(frozen=True)
class Run:
    """A simulated run: end effector at t_0..t_n, observations (what participants see) and controls."""

    positions: FloatArray  # (n + 1, 2)
    observations: FloatArray  # (n + 1, len(observation_columns))
    controls: FloatArray  # (n, p)

    def dev2(self, target: FloatArray) -> float:
        """``sum_{k>=1} |T_k - P_k|^2 / (n + 1)``: the squared deviation of SPEC.md 2.7."""
        n = int(self.controls.shape[0])
        total: float = np.sum((target[1:] - self.positions[1:]) ** 2).item()
        return total / (n + 1)

    def ctrl2(self) -> float:
        """``sum_k |u_k|^2 / n``: the squared control cost of SPEC.md 2.7."""
        total: float = np.sum(self.controls**2).item()
        return total / int(self.controls.shape[0])


def _drive(
    track: RoboTrack,
    trajectory: RoboTrajectory,
    policy: Callable[[int, FloatArray], FloatArray],
) -> Run:
    episode = Episode(track, trajectory)
    observations = [episode.observation()]
    while not episode.done:
        episode.advance(policy(episode.step, episode.joint_state()))
        observations.append(episode.observation())
    result = episode.result()
    return Run(result.positions, np.array(observations), result.controls)


def track_target(track: RoboTrack, trajectory: RoboTrajectory) -> Run:
    """The tracking oracle over ``trajectory`` (its ``lqr`` baseline run)."""
    oracle = Oracle(track.system(trajectory.system))
    positions, velocities = tracking_references(np.asarray(trajectory.target))

    def policy(k: int, x: FloatArray) -> FloatArray:
        return oracle.control(x, positions[k], velocities[k])

    return _drive(track, trajectory, policy)


def drive_to_point(
    track: RoboTrack, system: RoboSystem, initial_state: FloatArray, point: FloatArray, label: str
) -> Run:
    """The oracle from ``initial_state`` to the fixed ``point`` (reference velocity 0)."""
    oracle = Oracle(system)
    goal, still = np.asarray(point, dtype=np.float64), np.zeros(2)
    trajectory = _scratch_trajectory(track, system, initial_state, goal, label)
    return _drive(track, trajectory, lambda _k, x: oracle.control(x, goal, still))


def zero_input(track: RoboTrack, trajectory: RoboTrajectory) -> Run:
    """The all-zero input over ``trajectory`` (its ``zero`` baseline run)."""
    p = track.system(trajectory.system).control_dim
    return _drive(track, trajectory, lambda _k, _x: np.zeros(p))


def _scratch_trajectory(
    track: RoboTrack, system: RoboSystem, initial_state: FloatArray, point: FloatArray, label: str
) -> RoboTrajectory:
    return RoboTrajectory(
        file=f"{label}.csv",
        system=system.name,
        sysid=system.sysid,
        repetition=0,
        phase=system.phase,
        target=np.tile(point, (track.n_steps + 1, 1)),
        initial_state=np.asarray(initial_state, dtype=np.float64),
        baselines=PLACEHOLDER_BASELINES,
    )
