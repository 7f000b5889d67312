"""One 0.01 s control step with the reference numerics: a fresh LSODA integration per step.

Two drivers compute the same end state bit for bit:

* :func:`step_solve_ivp` is the reference way (the oracle): ``solve_ivp(method="LSODA")`` from
  ``t_k`` to ``t_{k+1}`` with 101 ``t_eval`` points and default tolerances; the step's result is the
  last ``t_eval`` value.
* :func:`step_lsoda` calls the low-level routine that ``solve_ivp``'s LSODA wraps
  (``scipy.integrate._odepack.lsoda``) with exactly the arguments that wrapper passes: fresh work
  arrays and state buffers, ``itask=5`` (one internal step per call, never past ``tcrit = t_{k+1}``
  stored in ``rwork[0]``), ``istate`` 1 then 2, finite-difference full Jacobian (``jt=2``), at most
  500 steps per call, orders 12/5, no first/min/max step. It skips the ``OdeSolver``/``ode``
  objects and the dense output; the last ``t_eval`` value equals the routine's own end state (the
  Nordsieck interpolant evaluated at ``x = 0``), so nothing changes but the overhead.

Both hand the solver a private copy of the state: the right-hand side may write into it (the
prismatic joint-limit rule, see :mod:`simulators.robo.dynamics`), and the low-level routine works on
the array it is given in place. The returned array is new and owned by the caller.

The scipy version is pinned (pyproject.toml); the bit-identity of the two drivers is a test.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

import numpy as np
from scipy.integrate import _odepack, solve_ivp

from simulators.bundle import FloatArray
from simulators.robo.dynamics import Rhs

#: scipy's ``ode('lsoda')`` defaults that ``solve_ivp`` leaves alone.
_MXSTEP: Final = 500
_MAX_ORDER_NONSTIFF: Final = 12
_MAX_ORDER_STIFF: Final = 5
_JT_FINITE_DIFFERENCE_FULL: Final = 2
_ITASK_ONE_STEP_NOT_PAST_TCRIT: Final = 5
_STATE_DOUBLES: Final = 240
_STATE_INTS: Final = 48
#: Internal LSODA steps allowed per 0.01 s control step. Real robots need a handful (forces are
#: clipped); only degenerate dynamics crawl, and solve_ivp would then loop for hours. Hitting the
#: cap is a failed step (the simulation is reported as diverged), never a silently different answer.
MAX_INTERNAL_STEPS: Final = 20_000


class StepError(RuntimeError):
    """A step could not be completed: LSODA gave up, or the dynamics overflowed; the message says why."""


#: What the scalar right-hand sides raise on absurd states (``x**2`` overflow, ``sin(inf)``, a
#: singular mass matrix) and solve_ivp on a non-finite state: the simulation has diverged.
_ARITHMETIC_FAILURES = (ArithmeticError, ValueError)


Driver = Callable[[Rhs, FloatArray, float, float, float, float, int], FloatArray]


def step_solve_ivp(
    rhs: Rhs, x: FloatArray, t0: float, t1: float, rtol: float, atol: float, n_eval: int
) -> FloatArray:
    """The reference step: ``solve_ivp(LSODA)`` on ``[t0, t1]`` with ``n_eval`` points, last point."""
    try:
        sol = solve_ivp(
            rhs,
            (t0, t1),
            np.array(x, dtype=np.float64),
            method="LSODA",
            t_eval=np.linspace(t0, t1, n_eval),
            rtol=rtol,
            atol=atol,
        )
    except _ARITHMETIC_FAILURES as exc:
        raise StepError(f"the dynamics failed on [{t0}, {t1}]: {exc!r}") from exc
    if sol.status != 0 or sol.y.shape[1] != n_eval:
        raise StepError(f"LSODA failed on [{t0}, {t1}]: {sol.message}")
    out: FloatArray = sol.y[:, -1].copy()
    return out


class _Workspace:
    """Zeroed, pre-sized LSODA work arrays for a state of ``n`` numbers; copied fresh every step."""

    def __init__(self, n: int) -> None:
        lrn = 20 + (_MAX_ORDER_NONSTIFF + 4) * n
        lrs = 22 + (_MAX_ORDER_STIFF + 4) * n + n * n
        self.rwork = np.zeros(max(lrn, lrs), dtype=np.float64)
        self.iwork = np.zeros(20 + n, dtype=np.int32)
        self.iwork[5] = _MXSTEP
        self.iwork[7] = _MAX_ORDER_NONSTIFF
        self.iwork[8] = _MAX_ORDER_STIFF
        self.state_doubles = np.zeros(_STATE_DOUBLES, dtype=np.float64)
        self.state_ints = np.zeros(_STATE_INTS, dtype=np.int32)


_WORKSPACES: dict[int, _Workspace] = {}


def _no_jacobian() -> None:
    return None


def step_lsoda(
    rhs: Rhs, x: FloatArray, t0: float, t1: float, rtol: float, atol: float, n_eval: int = 0
) -> FloatArray:
    """The same step as :func:`step_solve_ivp`, calling the low-level LSODA routine directly.

    ``n_eval`` is accepted for signature compatibility only: the end state does not depend on it.
    """
    n = int(x.shape[0])
    ws = _WORKSPACES.get(n)
    if ws is None:
        ws = _WORKSPACES[n] = _Workspace(n)
    rwork = ws.rwork.copy()
    rwork[0] = t1  # tcrit, as LSODA.__init__ injects t_bound
    iwork = ws.iwork.copy()
    state_doubles = ws.state_doubles.copy()
    state_ints = ws.state_ints.copy()
    atol_arr = np.asarray(atol)  # what validate_tol hands over
    lsoda = _odepack.lsoda
    y = np.array(x, dtype=np.float64)  # private: modified in place by the routine and the RHS
    t = t0
    istate = 1
    for _ in range(MAX_INTERNAL_STEPS):
        if t >= t1:
            return y
        try:
            y, t, istate = lsoda(
                rhs,
                y,
                t,
                t1,
                rtol,
                atol_arr,
                _ITASK_ONE_STEP_NOT_PAST_TCRIT,
                istate,
                rwork,
                iwork,
                _no_jacobian,
                _JT_FINITE_DIFFERENCE_FULL,
                (),
                1,
                (),
                state_doubles,
                state_ints,
            )
        except _ARITHMETIC_FAILURES as exc:
            raise StepError(f"the dynamics failed on [{t0}, {t1}] near t={t}: {exc!r}") from exc
        if istate < 0:
            raise StepError(f"LSODA failed on [{t0}, {t1}] at t={t}: istate={istate}")
        istate = 2
    if t >= t1:
        return y
    raise StepError(
        f"LSODA made no progress on [{t0}, {t1}]: {MAX_INTERNAL_STEPS} internal steps, at t={t}"
    )


DRIVERS: dict[str, Driver] = {"fast": step_lsoda, "solve_ivp": step_solve_ivp}


def driver_named(name: str) -> Driver:
    """The step driver called ``name`` (``fast`` or ``solve_ivp``)."""
    try:
        return DRIVERS[name]
    except KeyError:
        raise ValueError(
            f"unknown ROBO step driver {name!r}: expected one of {sorted(DRIVERS)}"
        ) from None
