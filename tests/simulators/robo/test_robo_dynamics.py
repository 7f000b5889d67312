"""Equations of motion, the control interface and forward kinematics on hand-checkable cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simulators.bundle import FloatArray, RoboSystem, RoboTrack
from simulators.robo.dynamics import generalised_force, model_for, solve
from simulators.robo.kinematics import observation, observer_for


def _of_kind(track: RoboTrack, kind: str) -> list[RoboSystem]:
    return [s for s in track.systems if s.kind == kind]


def test_interface_map_scales_clips_and_zeroes_nan(track: RoboTrack) -> None:
    system = track.system("great-proficient-bumblebee")  # rectangular q x 2q interface
    A = system.interface_matrix
    u = np.array([0.001, -0.002, 0.003, 0.0005])
    assert np.allclose(generalised_force(system, u), 1000 * A @ u, rtol=1e-15, atol=0)
    big = np.array([100.0, -100.0, 100.0, -100.0])
    assert np.all(np.abs(generalised_force(system, big)) <= 1e4)
    assert np.array_equal(generalised_force(system, big), np.clip(1000 * A @ big, -1e4, 1e4))
    tau = generalised_force(system, np.array([np.nan, 0.0, 0.0, 0.0]))
    nan_rows = np.isnan(A @ np.array([np.nan, 0, 0, 0]))
    assert np.all(tau[nan_rows] == 0.0)
    huge = np.array([np.inf, 0.0, 0.0, 0.0])
    assert np.array_equal(generalised_force(system, huge), np.sign(A[:, 0]) * 1e4)
    # row 0 mixes +inf and -inf (NaN -> 0), row 1 sums to -inf (clipped)
    assert np.array_equal(generalised_force(system, np.array([np.inf, np.inf, 0, 0])), [0.0, -1e4])


def test_prismatic_accelerations_are_force_over_mass_minus_gravity(track: RoboTrack) -> None:
    for system in _of_kind(track, "Prismatic2"):
        m1, m2 = system.masses
        tau = np.array([7.0, -3.0])
        x = np.array([0.1, -0.2, 0.3, -0.4])
        dx = model_for(system).rhs(tau)(0.0, x)
        assert np.allclose(dx, [0.3, -0.4, 7.0 / (m1 + m2) - 9.81, -3.0 / m2], rtol=1e-14)


@pytest.mark.parametrize(
    ("extension", "velocity", "stopped"),
    [
        (1.0, 1.0, True),  # at the upper wall moving out
        (1.0, -1.0, False),  # at the upper wall moving back in
        (-1.0, -1.0, True),  # at the lower wall moving out
        (-1.0, 1.0, False),
        (0.999, 1.0, False),  # inside
    ],
)
def test_prismatic_limit_zeroes_the_solvers_velocity(
    track: RoboTrack, extension: float, velocity: float, stopped: bool
) -> None:
    """At a wall moving outward the velocity slot of the *given* array becomes 0 (SPEC.md 2.3)."""
    system = track.system("great-piquant-bumblebee")
    (L1, L2), (l1, l2) = system.lengths, system.joint_limits
    x = np.array([extension * l1 - L1, extension * l2 - L2, velocity, velocity])
    rhs = model_for(system).rhs(np.zeros(2))
    dx = rhs(0.0, x)
    expected_v = 0.0 if stopped else velocity
    assert list(x[2:]) == [expected_v, expected_v]  # the solver's state itself
    assert list(dx[:2]) == [expected_v, expected_v]
    assert list(dx[2:]) == [pytest.approx(-9.81), 0.0]  # the acceleration is left alone


def test_hanging_arms_are_at_rest(track: RoboTrack) -> None:
    """Hanging straight down with no force, both rotational kinds are in equilibrium."""
    for system in _of_kind(track, "Rotational2"):
        dx = model_for(system).rhs(np.zeros(2))(0.0, np.array([-math.pi / 2, 0.0, 0.0, 0.0]))
        assert np.allclose(dx, 0.0, atol=1e-12)
    for system in _of_kind(track, "Rotational3"):
        dx = model_for(system).rhs(np.zeros(3))(0.0, np.full(6, math.pi) * [1, 1, 1, 0, 0, 0])
        assert np.allclose(dx, 0.0, atol=1e-12)


def _energy(system: RoboSystem, x: FloatArray) -> float:
    """Kinetic + potential energy from the point masses and inertias (independent of the model)."""
    q = system.num_joints
    pos, vel = x[:q], x[q:]
    r, m, inertia = system.masslocs, system.masses, system.inertias
    energy, base, base_v = 0.0, np.zeros(2), np.zeros(2)
    angle, rate = 0.0, 0.0
    for i in range(q):
        if system.kind == "Rotational2":
            angle, rate = angle + pos[i], rate + vel[i]
            direction = np.array([math.cos(angle), math.sin(angle)])
            d_dir = np.array([-math.sin(angle), math.cos(angle)]) * rate
        else:
            angle, rate = pos[i], vel[i]
            direction = np.array([math.sin(angle), math.cos(angle)])
            d_dir = np.array([math.cos(angle), -math.sin(angle)]) * rate
        com, com_v = base + r[i] * direction, base_v + r[i] * d_dir
        energy += 0.5 * m[i] * com_v @ com_v + 0.5 * inertia[i] * rate**2 + m[i] * 9.81 * com[1]
        base, base_v = base + system.lengths[i] * direction, base_v + system.lengths[i] * d_dir
    return float(energy)


@pytest.mark.parametrize("kind", ["Rotational2", "Rotational3"])
def test_friction_free_motion_conserves_energy(track: RoboTrack, kind: str) -> None:
    """With friction removed and no force, the models conserve the energy computed independently.

    This checks the mass matrix, the Coriolis/centripetal and the gravity terms together.
    """
    from dataclasses import replace

    from scipy.integrate import solve_ivp

    for system in _of_kind(track, kind)[:2]:
        free = replace(system, friction=0.0)
        q = free.num_joints
        rhs = model_for(free).rhs(np.zeros(q))
        x0 = np.array([0.3, -1.1, 0.7][:q] + [1.5, -0.5, 2.0][:q])
        sol = solve_ivp(rhs, (0.0, 2.0), x0, method="DOP853", rtol=1e-11, atol=1e-11)
        e0, e1 = _energy(free, x0), _energy(free, sol.y[:, -1])
        assert abs(e1 - e0) < 1e-7 * max(1.0, abs(e0)), (system.name, e0, e1)
        # and with the bundle's friction the energy goes down
        lossy = solve_ivp(model_for(system).rhs(np.zeros(q)), (0.0, 2.0), x0, rtol=1e-9, atol=1e-9)
        assert _energy(system, lossy.y[:, -1]) < e0 - 1e-3


def test_forward_kinematics_of_simple_poses(track: RoboTrack) -> None:
    r2 = track.system("great-devious-beetle")
    L1, L2 = r2.lengths
    obs = observation(r2, np.array([0.0, math.pi / 2, 0.0, 0.0]))
    assert np.allclose(obs, [L1, L2, L1, 0.0, 0, 0, 0, 0], atol=1e-15)
    r3 = track.system("talented-ruddy-butterfly")
    a, b, c = r3.lengths
    obs = observation(r3, np.array([0.0, math.pi / 2, math.pi, 0.0, 0.0, 0.0]))
    assert np.allclose(obs[:6], [b, a - c, b, a, 0.0, a], atol=1e-15)
    p2 = track.system("lush-piquant-bumblebee")
    L1, L2 = p2.lengths
    obs = observation(p2, np.array([0.25, -0.5, 1.5, -2.5]))
    assert np.array_equal(obs, [L2 - 0.5, L1 + 0.25, 0.0, L1 + 0.25, -2.5, 1.5, 0.0, 1.5])


def test_observation_velocities_are_time_derivatives(track: RoboTrack) -> None:
    """Velocity entries equal the central difference of the position entries along q + t dq."""
    rng = np.random.default_rng(7)
    for system in track.systems:
        observe, q = observer_for(system), system.num_joints
        n_points = len(system.observation_columns) // 2
        assert list(system.observation_columns[n_points:]) == [
            "d" + c for c in system.observation_columns[:n_points]
        ]
        x = rng.uniform(-1.0, 1.0, size=2 * q)
        h = 1e-6
        ahead, behind = x.copy(), x.copy()
        ahead[:q] += h * x[q:]
        behind[:q] -= h * x[q:]
        numeric = (observe(ahead)[:n_points] - observe(behind)[:n_points]) / (2 * h)
        assert np.allclose(observe(x)[n_points:], numeric, atol=1e-8), system.name


def test_interface_map_equals_the_numpy_formula_bit_for_bit(track: RoboTrack) -> None:
    """The scalar implementation against the literal ``clip(1000 * nan_to_num(A @ u), ...)``."""
    rng = np.random.default_rng(11)
    special = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1e308, -1e308, 10.0, -10.0, 1e-320]
    for system in track.systems:
        A, p = system.interface_matrix, system.control_dim
        for i in range(200):
            u = rng.normal(scale=[0.001, 0.1, 10.0, 1e6][i % 4], size=p)
            if i % 5 == 0:
                u[rng.integers(p)] = special[(i // 5) % len(special)]
            with np.errstate(all="ignore"):
                expected = np.clip(1000 * np.nan_to_num(A @ u), -1e4, 1e4)
            got = generalised_force(system, u)
            assert got.dtype == np.float64
            assert np.array_equal(got, expected), (system.name, u)


@pytest.mark.parametrize("n", [2, 3])
def test_solve_is_numpys_solve_bit_for_bit(n: int) -> None:
    rng = np.random.default_rng(n)
    for _ in range(2000):
        root = rng.normal(size=(n, n))
        M = root @ root.T + rng.uniform(0.01, 3.0) * np.eye(n)  # mass matrices are SPD
        b = rng.normal(scale=rng.choice([1e-3, 1.0, 1e4]), size=n)
        assert np.array_equal(solve(M, b), np.linalg.solve(M, b))
    diagonal = np.diag(rng.uniform(0.1, 2.0, size=n))
    assert np.array_equal(solve(diagonal, b), np.linalg.solve(diagonal, b))
