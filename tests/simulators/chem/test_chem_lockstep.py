"""The lockstep RK45 equals one ``solve_ivp`` per instance and interval, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate._ivp import rk as scipy_rk

from simulators.bundle import ChemTrack
from simulators.chem import lockstep_rk45
from simulators.chem.lockstep_rk45 import integrate_lockstep
from simulators.chem.model import (
    SimulationError,
    inflows,
    interval_forcing,
    interval_t_eval,
    rhs,
)
from simulators.chem.reference import simulate_instance
from simulators.chem.scoring import simulate_y


def _problem(track: ChemTrack, controls: np.ndarray, rows: list[int]) -> tuple[np.ndarray, ...]:
    t_eval = interval_t_eval(track.timegrid, track.fine_resolution)
    x0 = np.array([track.instances[i].x0 for i in rows])
    rates = np.array([track.systems[track.instances[i].sysid].rates for i in rows])
    w = inflows(controls[rows], track.control_matrix, track.control_clip)
    return x0, rates, interval_forcing(w, 19, track.n_impulse_intervals), t_eval


def _assert_identical(track: ChemTrack, controls: np.ndarray, rows: list[int]) -> None:
    x0, rates, forcing, t_eval = _problem(track, controls, rows)
    fast = integrate_lockstep(
        rhs, x0, rates, forcing, t_eval, rtol=track.rtol, atol=track.atol, observe=range(15)
    )
    for j, row in enumerate(rows):
        ref = simulate_instance(
            x0[j], rates[j], forcing[j], t_eval, rtol=track.rtol, atol=track.atol
        )
        assert np.array_equal(fast.observed[j], ref), f"instance {row}: fine trajectory differs"
        assert np.array_equal(fast.coarse[j], ref[:, ::100].T), f"instance {row}: coarse differs"


def test_scipy_tableau_and_controller_constants_are_mirrored() -> None:
    rk45 = scipy_rk.RK45
    assert np.array_equal(lockstep_rk45._A, rk45.A)
    assert np.array_equal(lockstep_rk45._B, rk45.B)
    assert np.array_equal(lockstep_rk45._E, rk45.E)
    assert np.array_equal(lockstep_rk45._P, rk45.P)
    assert rk45.n_stages == lockstep_rk45._N_STAGES
    assert lockstep_rk45.SAFETY == scipy_rk.SAFETY
    assert lockstep_rk45.MIN_FACTOR == scipy_rk.MIN_FACTOR
    assert lockstep_rk45.MAX_FACTOR == scipy_rk.MAX_FACTOR
    assert -1 / (rk45.error_estimator_order + 1) == lockstep_rk45.ERROR_EXPONENT


def test_lockstep_equals_solve_ivp_for_ajoo(
    chem_track: ChemTrack, ajoo_controls: np.ndarray
) -> None:
    """Two instances of every system, every species at every fine-grid point."""
    rows = [i for s in range(12) for i in (50 * s + 3, 50 * s + 41)]
    _assert_identical(chem_track, ajoo_controls, rows)


def test_lockstep_equals_solve_ivp_under_extreme_controls(chem_track: ChemTrack) -> None:
    """Large, clipped and missing controls drive species below zero (the clamp at work)."""
    rng = np.random.default_rng(2021)
    controls = rng.uniform(-25, 25, (len(chem_track.instances), 8))
    controls[rng.random(controls.shape) < 0.1] = np.nan
    rows = [int(i) for i in rng.choice(len(chem_track.instances), 16, replace=False)]
    x0, rates, forcing, t_eval = _problem(chem_track, controls, rows)
    fast = integrate_lockstep(
        rhs, x0, rates, forcing, t_eval, rtol=chem_track.rtol, atol=chem_track.atol
    )
    assert fast.coarse.min() < 0, "the case should exercise the non-negativity clamp"
    _assert_identical(chem_track, controls, rows)


@pytest.mark.slow
def test_lockstep_equals_solve_ivp_for_all_600(
    chem_track: ChemTrack, ajoo_controls: np.ndarray
) -> None:
    rows = list(range(len(chem_track.instances)))
    _, fast = simulate_y(chem_track, ajoo_controls, rows, "lockstep")
    _, slow = simulate_y(chem_track, ajoo_controls, rows, "solve_ivp")
    assert np.array_equal(fast, slow)


def test_generic_problem_with_per_instance_parameters() -> None:
    """A different ODE (decay with forcing), intervals of unequal length, few t_eval points."""

    def decay(x: np.ndarray, rates: np.ndarray, forcing: np.ndarray) -> np.ndarray:
        d: np.ndarray = -rates * x + forcing
        return d

    rng = np.random.default_rng(5)
    n = 7
    x0 = rng.uniform(0.1, 2, (n, 3))
    rates = rng.uniform(0.1, 5, (n, 3))
    forcing = rng.uniform(-1, 1, (n, 4, 3))
    t_eval = np.array([np.linspace(a, b, 6) for a, b in [(0, 0.5), (0.5, 3), (3, 3.1), (3.1, 9)]])
    fast = integrate_lockstep(
        decay, x0, rates, forcing, t_eval, rtol=1e-6, atol=1e-9, observe=(0, 2)
    )
    assert fast.observed.shape == (n, 2, 21)
    from scipy.integrate import solve_ivp

    for i in range(n):
        y = x0[i]
        pieces = [y[[0, 2], None]]
        for k in range(4):
            sol = solve_ivp(
                lambda _t, x, k=k, i=i: decay(x, rates[i], forcing[i, k]),
                (t_eval[k, 0], t_eval[k, -1]),
                y,
                t_eval=t_eval[k],
                rtol=1e-6,
                atol=1e-9,
            )
            pieces.append(sol.y[[0, 2], 1:])
            y = sol.y[:, -1]
            assert np.array_equal(fast.coarse[i, k + 1], y)
        assert np.array_equal(fast.observed[i], np.hstack(pieces))


def test_blow_up_fails_like_solve_ivp() -> None:
    """dy/dt = y^2 from y = 1 has a pole at t = 1: both paths report the step-size underflow."""

    def square(x: np.ndarray, rates: np.ndarray, forcing: np.ndarray) -> np.ndarray:
        d: np.ndarray = rates * x * x
        return d

    x0 = np.array([[1.0], [0.1]])
    rates = np.ones((2, 1))
    forcing = np.zeros((2, 1, 1))
    t_eval = np.linspace(0.0, 2.0, 11)[None, :]
    with pytest.raises(SimulationError) as fast:
        integrate_lockstep(square, x0, rates, forcing, t_eval, rtol=1e-3, atol=1e-6)
    assert (fast.value.instance, fast.value.interval) == (0, 0)
    from scipy.integrate import solve_ivp

    sol = solve_ivp(lambda _t, x: x * x, (0.0, 2.0), [1.0], t_eval=t_eval[0])
    assert sol.status == -1  # the same failure in scipy
    assert "step size" in str(fast.value)
