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

**Work bounds.** No budget counts the simulator's time, and controls can make a step far more
expensive (forces held at their clip spin a rotational arm: ~65x the zero input's work; a
prismatic arm chattering at its joint limit crawls in 2.6e-7 s steps). A :class:`WorkMeter`
bounds what one controller can make the worker compute, in evaluations of the dynamics (the
right-hand side, finite-difference Jacobians included: LSODA's own count, deterministic): at most
:data:`MAX_RHS_PER_STEP` per 0.01 s step, :data:`MAX_INTERNAL_STEPS` internal LSODA steps per
step, and :data:`MAX_RHS_PER_TRAJECTORY` per trajectory. Honest controls stay well below
(``bench/robo_sim_work.py``, BENCHMARKS.md "ROBO simulator work"), so no honest result changes;
a step that would exceed a bound is not taken and raises :class:`WorkLimitError` naming the rule
(``simulation_step_work``, ``simulation_trajectory_work``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

import numpy as np
from scipy.integrate import _odepack, solve_ivp

from simulators.bundle import FloatArray
from simulators.robo.dynamics import Rhs

__all__ = [
    "DRIVERS",
    "MAX_INTERNAL_STEPS",
    "MAX_RHS_PER_STEP",
    "MAX_RHS_PER_TRAJECTORY",
    "STEP_WORK_RULE",
    "TRAJECTORY_WORK_RULE",
    "StepError",
    "WorkLimitError",
    "WorkMeter",
    "driver_named",
    "step_lsoda",
    "step_solve_ivp",
]

#: scipy's ``ode('lsoda')`` defaults that ``solve_ivp`` leaves alone.
_MXSTEP: Final = 500
_MAX_ORDER_NONSTIFF: Final = 12
_MAX_ORDER_STIFF: Final = 5
_JT_FINITE_DIFFERENCE_FULL: Final = 2
_ITASK_ONE_STEP_NOT_PAST_TCRIT: Final = 5
_STATE_DOUBLES: Final = 240
_STATE_INTS: Final = 48
#: LSODA's count of right-hand-side evaluations so far, IWORK(12), updated in place by each call
_IWORK_NFE: Final = 11
#: more than one internal LSODA step can evaluate the dynamics (see step_lsoda)
_MAX_RHS_PER_INTERNAL_STEP: Final = 256
#: Internal LSODA steps allowed per 0.01 s control step. Real robots need a handful (forces are
#: clipped); only degenerate dynamics crawl, and solve_ivp would then loop for hours. Hitting the
#: cap is a failed step (rule ``simulation_step_work``), never a silently different answer.
MAX_INTERNAL_STEPS: Final = 20_000
#: Evaluations of the dynamics allowed per control step (~0.5 s of worker CPU): the internal-step
#: cap above allows ~40,000 at the two per step a crawling integration takes; this one holds when
#: the integrator also retries and re-estimates its Jacobian on every step.
MAX_RHS_PER_STEP: Final = 60_000
#: Evaluations of the dynamics allowed per trajectory (~0.6 s of worker CPU, a fiftieth of the
#: controller's own 32 s trajectory budget; ~87x the zero input's median): 3x the most a naive
#: learned controller needed on any of the 480 trajectories (33,002), 4x random N(0, 1) inputs;
#: forces held at their clip on every step (the audit's 40-70x) pass it on 80 of them.
MAX_RHS_PER_TRAJECTORY: Final = 100_000

STEP_WORK_RULE: Final = "simulation_step_work"
TRAJECTORY_WORK_RULE: Final = "simulation_trajectory_work"


class StepError(RuntimeError):
    """A step could not be completed: LSODA gave up, or the dynamics overflowed; the message says why."""


class WorkLimitError(StepError):
    """The step would have needed more work than a bound allows; ``rule`` says which bound."""

    def __init__(self, rule: str, message: str) -> None:
        super().__init__(message)
        self.rule = rule


class WorkMeter:
    """Counts one trajectory's evaluations of the dynamics against the per-step and
    per-trajectory bounds; a driver asks :meth:`allowance` before a step and :meth:`charge`s it."""

    def __init__(
        self,
        per_step: int = MAX_RHS_PER_STEP,
        per_trajectory: int = MAX_RHS_PER_TRAJECTORY,
        internal_steps: int = MAX_INTERNAL_STEPS,
    ) -> None:
        if min(per_step, per_trajectory, internal_steps) < 1:
            raise ValueError("work bounds must be positive")
        self.per_step = per_step
        self.per_trajectory = per_trajectory
        self.internal_steps = internal_steps
        self.used = 0  # evaluations of the trajectory's completed steps
        self.peak_step = 0  # the most one completed step needed

    def allowance(self) -> int:
        """How many evaluations the next step may use."""
        return min(self.per_step, self.per_trajectory - self.used)

    def charge(self, evaluations: int) -> None:
        self.used += evaluations
        self.peak_step = max(self.peak_step, evaluations)

    def exceeded(self, evaluations: int, t0: float, t1: float, t: float) -> WorkLimitError:
        """The error for a step on ``[t0, t1]`` that reached ``evaluations`` at ``t``."""
        if self.per_step <= self.per_trajectory - self.used:
            return WorkLimitError(
                STEP_WORK_RULE,
                f"simulating the step [{t0}, {t1}] under these controls needed more than "
                f"{self.per_step:,} evaluations of the dynamics, the bound per step (stopped "
                f"at t={t})",
            )
        return WorkLimitError(
            TRAJECTORY_WORK_RULE,
            f"simulating this trajectory under these controls needed more than "
            f"{self.per_trajectory:,} evaluations of the dynamics, the bound per trajectory "
            f"({self.used:,} before the step [{t0}, {t1}]; stopped at t={t})",
        )


#: What the scalar right-hand sides raise on absurd states (``x**2`` overflow, ``sin(inf)``, a
#: singular mass matrix) and solve_ivp on a non-finite state: the simulation has diverged.
_ARITHMETIC_FAILURES = (ArithmeticError, ValueError)


#: ``driver(rhs, x, t0, t1, rtol, atol, n_eval, meter)``; ``meter`` (optional) bounds the work
Driver = Callable[..., FloatArray]


class _CountedRhs:
    """``rhs`` that counts its calls and stops the integration past ``limit`` (solve_ivp's LSODA
    does not expose its own count)."""

    def __init__(self, rhs: Rhs, limit: int, meter: WorkMeter, t0: float, t1: float) -> None:
        self.rhs, self.limit, self.meter, self.t0, self.t1 = rhs, limit, meter, t0, t1
        self.calls = 0

    def __call__(self, t: float, x: FloatArray) -> FloatArray:
        self.calls += 1
        if self.calls > self.limit:
            raise self.meter.exceeded(self.calls, self.t0, self.t1, t)
        return self.rhs(t, x)


def step_solve_ivp(
    rhs: Rhs,
    x: FloatArray,
    t0: float,
    t1: float,
    rtol: float,
    atol: float,
    n_eval: int,
    meter: WorkMeter | None = None,
) -> FloatArray:
    """The reference step: ``solve_ivp(LSODA)`` on ``[t0, t1]`` with ``n_eval`` points, last point."""
    counted = None if meter is None else _CountedRhs(rhs, meter.allowance(), meter, t0, t1)
    try:
        sol = solve_ivp(
            counted or rhs,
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
    if meter is not None and counted is not None:
        meter.charge(counted.calls)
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
    rhs: Rhs,
    x: FloatArray,
    t0: float,
    t1: float,
    rtol: float,
    atol: float,
    n_eval: int = 0,
    meter: WorkMeter | None = None,
) -> FloatArray:
    """The same step as :func:`step_solve_ivp`, calling the low-level LSODA routine directly.

    ``n_eval`` is accepted for signature compatibility only: the end state does not depend on it.
    With a ``meter``, the step stops (:class:`WorkLimitError`) as soon as LSODA's count of
    evaluations passes the meter's allowance, and is charged to it when it completes.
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
    if meter is None:
        allowance, internal_steps, check_from = 0, MAX_INTERNAL_STEPS, MAX_INTERNAL_STEPS
    else:
        allowance, internal_steps = meter.allowance(), meter.internal_steps
        # one internal step evaluates the dynamics at most ~200 times (10 convergence and 10
        # error-test failures of <= 3 corrector iterations and a Jacobian each): before this
        # many internal steps the allowance cannot be spent, so honest steps never pay a check
        check_from = allowance // _MAX_RHS_PER_INTERNAL_STEP
    for i in range(internal_steps):
        if t >= t1:
            if meter is not None:
                meter.charge(int(iwork[_IWORK_NFE]))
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
        if i >= check_from and iwork[_IWORK_NFE] > allowance:
            raise meter.exceeded(int(iwork[_IWORK_NFE]), t0, t1, t)  # type: ignore[union-attr]
    if t >= t1:
        if meter is not None:
            meter.charge(int(iwork[_IWORK_NFE]))
        return y
    message = (
        f"LSODA made no progress on [{t0}, {t1}] under these controls: {internal_steps:,} "
        f"internal steps, the bound per step, reached only t={t}"
    )
    raise WorkLimitError(STEP_WORK_RULE, message)


DRIVERS: dict[str, Driver] = {"fast": step_lsoda, "solve_ivp": step_solve_ivp}


def driver_named(name: str) -> Driver:
    """The step driver called ``name`` (``fast`` or ``solve_ivp``)."""
    try:
        return DRIVERS[name]
    except KeyError:
        raise ValueError(
            f"unknown ROBO step driver {name!r}: expected one of {sorted(DRIVERS)}"
        ) from None
