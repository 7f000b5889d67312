"""The reference CHEM simulation: one ``scipy.integrate.solve_ivp(method="RK45")`` per coarse interval.

This is the straightforward way SPEC.md 1.3 describes, kept as the oracle the fast path
(:mod:`simulators.chem.lockstep_rk45`) is held to, bit for bit. It is slow (about 20 ms per
instance) and used by tests, the benchmark and ``method="solve_ivp"``.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from simulators.chem.model import FloatArray, SimulationError, rhs

__all__ = ["simulate_instance"]


def simulate_instance(
    x0: FloatArray,
    rates: FloatArray,
    forcing: FloatArray,
    t_eval: FloatArray,
    *,
    rtol: float,
    atol: float,
    instance: int = 0,
) -> FloatArray:
    """The full state of one instance on the fine grid, ``(15, n_fine)``.

    ``forcing`` is the inflow per coarse interval, ``(n_intervals, 8)`` (zero rows after the
    impulse); ``t_eval`` the per-interval evaluation points, ``(n_intervals, points)``. Interval k
    starts from the last ``t_eval`` value of interval k - 1. Raises :class:`SimulationError` when
    the solver fails (``instance`` only labels the error).
    """
    n_intervals, points = t_eval.shape
    fine = np.empty((x0.shape[0], n_intervals * (points - 1) + 1))
    y = np.asarray(x0, dtype=np.float64)
    fine[:, 0] = y
    for k in range(n_intervals):
        if not np.isfinite(y).all():
            raise SimulationError("non-finite state at the start of the interval", instance, k)
        w = forcing[k]
        sol = solve_ivp(
            lambda _t, x, w=w: rhs(x, rates, w),
            (t_eval[k, 0], t_eval[k, -1]),
            y,
            method="RK45",
            t_eval=t_eval[k],
            rtol=rtol,
            atol=atol,
        )
        if sol.status != 0:
            raise SimulationError(f"solve_ivp failed: {sol.message}", instance, k)
        start = k * (points - 1)
        fine[:, start : start + points] = sol.y
        y = sol.y[:, -1]
    return fine
