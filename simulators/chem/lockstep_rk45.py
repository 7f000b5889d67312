"""scipy's RK45, run for many independent instances at once and bit-identical to ``solve_ivp``.

Every instance integrates its own sequence of coarse intervals, restarting the solver on each one
exactly as the reference does with one ``solve_ivp(method="RK45", t_eval=...)`` call per interval
(:mod:`simulators.chem.reference`). Instances keep their own time, step size, state, stage matrix,
interval and ``t_eval`` position; each loop iteration makes one step attempt for every instance
still running, so instances never wait for each other (one may be rejecting a step in interval 2
while another starts interval 7). Instances that finish their last interval leave the arrays.

What is mirrored from scipy 1.17 (``scipy/integrate/_ivp/rk.py``, ``base.py``, ``common.py``,
``ivp.py``), operation for operation:

* the initial step selection ``select_initial_step`` at every restart (two right-hand side calls),
* the minimum step ``10 * |nextafter(t, inf) - t|``, clamping a new step up to it and failing when a
  retried step falls below it,
* ``t_new = t + h``, truncated to the interval end, then ``h = t_new - t``,
* the stage combinations, the solution and the error estimate as matrix-vector products of the
  transposed stage matrix with the tableau rows, the scale ``atol + max(|y|, |y_new|) * rtol``, the
  RMS norm ``sqrt(x . x) / sqrt(n)``,
* the step-size controller: ``0.9 * err ** -0.2`` bounded by 10 (and by 1 after a rejection in the
  same step) on acceptance, by 0.2 below on rejection, with Python ``min``/``max`` semantics,
* the dense output used for ``t_eval``: ``Q = K.T @ P``, ``x = (t_eval - t_old) / h``, the cumulative
  powers of x, ``h * (Q @ p) + y_old``; the last ``t_eval`` point (x = 1) is the restart state.

Bit-identity does not come for free (see the team's ``notes/numerics.md``): BLAS kernels sum small
dot products in kernel-specific orders (with FMA), so the products are done with ``np.matmul`` on
stacked operands laid out exactly like scipy's (a per-instance view of the transposed ``(7, n)``
stage matrix), which makes numpy issue one BLAS call per instance with the arguments ``np.dot``
uses; the norm uses ``np.vecdot`` (one ``ddot`` per instance); dense-output products are grouped by
the number of ``t_eval`` points in the step, so each call has the shape of scipy's; and the step
factor is raised to its power with the scalar ``pow`` (numpy's SIMD array power differs in the
last bit in a few percent of cases).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from simulators.chem.model import FloatArray, IntArray, SimulationError

__all__ = [
    "ERROR_EXPONENT",
    "MAX_FACTOR",
    "MIN_FACTOR",
    "SAFETY",
    "LockstepResult",
    "integrate_lockstep",
]

#: right-hand side ``f(x (m, n), rates (m, r), forcing (m, f)) -> (m, n)``, elementwise per row
NDArrayBool = NDArray[np.bool_]
Rhs = Callable[[FloatArray, FloatArray, FloatArray], FloatArray]

# The Dormand-Prince 5(4) tableau and dense-output matrix written exactly as scipy's RK45 class
# writes them (scipy/integrate/_ivp/rk.py, BSD-3-Clause), so Python evaluates the same doubles;
# tests assert equality with scipy's arrays. Kept here rather than imported so that scoring does
# not pay for importing scipy.integrate (about half a second), which only the reference path needs.
_A: Final[FloatArray] = np.array(
    [
        [0, 0, 0, 0, 0],
        [1 / 5, 0, 0, 0, 0],
        [3 / 40, 9 / 40, 0, 0, 0],
        [44 / 45, -56 / 15, 32 / 9, 0, 0],
        [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0],
        [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
    ]
)
_B: Final[FloatArray] = np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_E: Final[FloatArray] = np.array(
    [-71 / 57600, 0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40]
)
_P: Final[FloatArray] = np.array(
    [
        [1, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
        [0, 0, 0, 0],
        [0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
        [0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
        [0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
        [0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
        [0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
    ]
)
_N_STAGES: Final = 6
_ERROR_ESTIMATOR_ORDER: Final = 4
#: scipy's step-size controller constants (rk.py) and exponents (RungeKutta.__init__, common.py)
SAFETY: Final = 0.9
MIN_FACTOR: Final = 0.2
MAX_FACTOR: Final = 10.0
ERROR_EXPONENT: Final = -1 / (_ERROR_ESTIMATOR_ORDER + 1)
INITIAL_STEP_EXPONENT: Final = 1 / (_ERROR_ESTIMATOR_ORDER + 1)
_DENSE_ORDER: Final = _P.shape[1]


@dataclass(frozen=True)
class LockstepResult:
    """Observed components on the fine grid and full states at the coarse grid points."""

    observed: FloatArray  # (N, n_observed, n_fine)
    coarse: FloatArray  # (N, n_intervals + 1, n): the start state of every interval, then the end
    step_attempts: int  # total RK45 step attempts over all instances and intervals
    iterations: int  # lockstep loop iterations (the longest instance's number of attempts)


def _pow(base: FloatArray, exponent: float) -> FloatArray:
    """``base ** exponent`` with the scalar C ``pow`` per element, as scipy's float64 scalars do.

    ``0 ** negative`` gives ``inf`` like a numpy scalar (Python floats would raise).
    """
    out = [b**exponent if b != 0.0 else (np.inf if exponent < 0 else 0.0) for b in base.tolist()]
    return np.array(out, dtype=np.float64)


def _rms(x: FloatArray) -> FloatArray:
    """scipy's ``norm``: ``np.linalg.norm(row) / row.size ** 0.5`` for every row of ``x``."""
    norms: FloatArray = np.sqrt(np.vecdot(x, x)) / x.shape[-1] ** 0.5
    return norms


def _initial_step(
    rhs: Rhs,
    t0: FloatArray,
    t_bound: FloatArray,
    y0: FloatArray,
    f0: FloatArray,
    rates: FloatArray,
    forcing: FloatArray,
    rtol: float,
    atol: float,
) -> FloatArray:
    """``scipy.integrate._ivp.common.select_initial_step`` for every row (direction +1, no max step)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        length = np.abs(t_bound - t0)
        scale = atol + np.abs(y0) * rtol
        d0 = _rms(y0 / scale)
        d1 = _rms(f0 / scale)
        h0 = np.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / d1)
        h0 = np.where(length < h0, length, h0)  # min(h0, interval_length)
        f1 = rhs(y0 + h0[:, None] * f0, rates, forcing)
        d2 = _rms((f1 - f0) / scale) / h0
        tiny = (d1 <= 1e-15) & (d2 <= 1e-15)
        h1_tiny = np.where(h0 * 1e-3 > 1e-6, h0 * 1e-3, 1e-6)  # max(1e-6, h0 * 1e-3)
        larger = np.where(d2 > d1, d2, d1)  # max(d1, d2)
        h1 = np.where(
            tiny, h1_tiny, _pow(np.where(tiny, 1.0, 0.01 / larger), INITIAL_STEP_EXPONENT)
        )
        h = 100 * h0  # min(100 * h0, h1, interval_length, max_step=inf)
        h = np.where(h1 < h, h1, h)
        return np.where(length < h, length, h)


@dataclass(frozen=True)
class _DensePoints:
    """Interpolated values at the t_eval points of one lockstep iteration's accepted steps."""

    row: IntArray  # per point: the step (row of the inputs) it belongs to
    col: IntArray  # per point: its t_eval column in the step's interval
    observed: FloatArray  # per point: the observed components, (points, n_observed)
    end_rows: IntArray  # the steps that reached their interval's last t_eval point
    end_states: FloatArray  # the full state there (the next interval's start), (len(end_rows), n)


def _dense_output(
    KT: FloatArray,
    t_old: FloatArray,
    h: FloatArray,
    y_old: FloatArray,
    first: IntArray,
    count: IntArray,
    interval: IntArray,
    t_eval: FloatArray,
    observe: IntArray,
) -> _DensePoints:
    """``RkDenseOutput`` of the steps just taken, at the ``count`` t_eval points from ``first`` on.

    Rows are steps sorted by ``count`` (ascending, all positive), each with its transposed stage
    matrix ``KT`` ``(n, 7)``. Only the observed components are interpolated at every point, the
    full state only at an interval's last point (the restart state); each value is computed as
    scipy computes it: ``h * (Q @ p)[k, q] + y_old[k]``.

    The elementwise parts run over all points at once. The ``Q @ p`` products are grouped by point
    count so each BLAS call has the shape of scipy's ``np.dot(Q, p)``, ``(n, 4) @ (4, count)``,
    with row-major operands (only the leading dimensions differ: every step's ``p`` and result
    are column blocks of one ``(4, points)`` and one ``(n, points)`` array, so one ``matmul`` per
    group needs no copies). The bit-identity tests against ``solve_ivp`` hold this to scipy.
    """
    total = int(count.sum())
    n = KT.shape[1]
    points = t_eval.shape[1]
    starts = np.cumsum(count) - count
    row = np.repeat(np.arange(count.size), count)
    col = first[row] + (np.arange(total) - starts[row])
    h_pt = h[row]
    x = (t_eval[interval[row], col] - t_old[row]) / h_pt
    # np.cumprod(np.tile(x, (4, 1)), axis=0) for every step at once: row j holds x ** (j + 1)
    powers = np.empty((_DENSE_ORDER, total))
    powers[0] = x
    for j in range(1, _DENSE_ORDER):
        np.multiply(powers[j - 1], x, out=powers[j])
    Q = np.matmul(KT, _P)  # per step scipy's K.T.dot(P), C-contiguous (n, 4)
    products = np.empty((n, total))  # column = point; a step's block is its (n, count) Q @ p
    counts, first_row, sizes = np.unique(count, return_index=True, return_counts=True)
    for c, r0, g in zip(counts.tolist(), first_row.tolist(), sizes.tolist(), strict=True):
        a = int(starts[r0])
        b = a + g * c
        np.matmul(
            Q[r0 : r0 + g],
            powers[:, a:b].reshape(_DENSE_ORDER, g, c).transpose(1, 0, 2),
            out=products[:, a:b].reshape(n, g, c).transpose(1, 0, 2),
        )
    observed = h_pt[:, None] * products[observe].T + y_old[row[:, None], observe]
    end = np.nonzero(col == points - 1)[0]
    end_rows = row[end]
    end_states = h_pt[end, None] * products[:, end].T + y_old[end_rows]
    return _DensePoints(row, col, observed, end_rows, end_states)


class _Slots:
    """The running instances' solver state, one row per instance (compacted as instances finish)."""

    def __init__(
        self,
        y0: FloatArray,
        rates: FloatArray,
        forcing0: FloatArray,
        t0: float,
        t_bound: float,
    ) -> None:
        n_inst, n = y0.shape
        self.ids: IntArray = np.arange(n_inst)
        self.interval: IntArray = np.zeros(n_inst, dtype=np.intp)
        self.pos: IntArray = np.zeros(n_inst, dtype=np.intp)  # next t_eval index in the interval
        self.t: FloatArray = np.full(n_inst, t0)
        self.t_bound: FloatArray = np.full(n_inst, t_bound)
        self.y: FloatArray = np.array(y0, dtype=np.float64)
        self.f: FloatArray = np.empty_like(self.y)
        self.h_abs: FloatArray = np.empty(n_inst)
        self.rejected = np.zeros(n_inst, dtype=bool)  # the current step had a rejected attempt
        self.rates: FloatArray = np.array(rates, dtype=np.float64)
        self.forcing: FloatArray = np.array(forcing0, dtype=np.float64)
        self.K: FloatArray = np.empty((n_inst, _N_STAGES + 1, n))

    def keep(self, mask: NDArrayBool) -> None:
        for name in (
            "ids", "interval", "pos", "t", "t_bound", "y", "f", "h_abs", "rejected", "rates",
            "forcing", "K",
        ):  # fmt: skip
            setattr(self, name, getattr(self, name)[mask])


def integrate_lockstep(
    rhs: Rhs,
    y0: FloatArray,
    rates: FloatArray,
    forcing: FloatArray,
    t_eval: FloatArray,
    *,
    rtol: float,
    atol: float,
    observe: Sequence[int] = (0,),
) -> LockstepResult:
    """Integrate every row of ``y0`` over all coarse intervals, like one ``solve_ivp`` per interval.

    ``rates`` ``(N, r)`` and ``forcing`` ``(N, n_intervals, f)`` are the per-instance parameters the
    right-hand side receives (forcing per interval); ``t_eval`` ``(n_intervals, points)`` the
    evaluation points of each interval (its first and last are the interval's ends). Returns the
    ``observe`` components on the fine grid (shared interval ends kept once) and the coarse states.
    Raises :class:`SimulationError` for the first instance whose solver fails.
    """
    n_inst, n = y0.shape
    n_intervals, points = t_eval.shape
    n_fine = n_intervals * (points - 1) + 1
    obs_idx = np.asarray(observe, dtype=np.intp)
    observed = np.empty((n_inst, n_fine, obs_idx.size))
    coarse = np.empty((n_inst, n_intervals + 1, n))
    coarse[:, 0] = y0
    observed[:, 0] = y0[:, obs_idx]
    starts = t_eval[:, 0]
    flat_t_eval = t_eval.ravel()
    ends = t_eval[:, -1]

    s = _Slots(y0, rates, forcing[:, 0], float(starts[0]), float(ends[0]))
    if not np.isfinite(s.y).all():
        bad = int(np.nonzero(~np.isfinite(s.y).all(axis=1))[0][0])
        raise SimulationError("non-finite initial state", bad, 0)
    s.f = rhs(s.y, s.rates, s.forcing)
    s.h_abs = _initial_step(rhs, s.t, s.t_bound, s.y, s.f, s.rates, s.forcing, rtol, atol)
    attempts = 0
    iterations = 0
    while s.ids.size:
        iterations += 1
        attempts += s.ids.size
        K = s.K
        KT = K.transpose(0, 2, 1)  # per instance the (n, 7) view scipy's np.dot(K.T, .) sees
        min_step = 10 * np.abs(np.nextafter(s.t, np.inf) - s.t)
        too_small = s.rejected & (s.h_abs < min_step)
        if too_small.any():
            i = int(np.nonzero(too_small)[0][0])
            raise SimulationError(
                "required step size is less than spacing between numbers",
                int(s.ids[i]),
                int(s.interval[i]),
            )
        h_abs = np.where(~s.rejected & (s.h_abs < min_step), min_step, s.h_abs)
        t_new = s.t + h_abs
        t_new = np.where(t_new - s.t_bound > 0, s.t_bound, t_new)
        h = t_new - s.t
        h_abs = np.abs(h)
        hc = h[:, None]

        y = s.y
        K[:, 0] = s.f
        for stage in range(1, _N_STAGES):
            dy = np.matmul(KT[:, :, :stage], _A[stage, :stage]) * hc
            K[:, stage] = rhs(y + dy, s.rates, s.forcing)
        y_new = y + hc * np.matmul(KT[:, :, :_N_STAGES], _B)
        f_new = rhs(y_new, s.rates, s.forcing)
        K[:, _N_STAGES] = f_new
        scale = atol + np.maximum(np.abs(y), np.abs(y_new)) * rtol
        error_norm = _rms(np.matmul(KT, _E) * hc / scale)

        accepted = error_norm < 1
        with np.errstate(invalid="ignore"):
            factor = SAFETY * _pow(error_norm, ERROR_EXPONENT)
        grow = np.where(
            error_norm == 0, MAX_FACTOR, np.where(factor < MAX_FACTOR, factor, MAX_FACTOR)
        )
        grow = np.where(s.rejected & ~(grow < 1), 1.0, grow)  # min(1, factor) after a rejection
        shrink = np.where(factor > MIN_FACTOR, factor, MIN_FACTOR)  # max(MIN_FACTOR, factor)
        s.h_abs = h_abs * np.where(accepted, grow, shrink)
        s.rejected = ~accepted

        acc = np.nonzero(accepted)[0]
        if acc.size == 0:
            continue
        t_old = s.t[acc]
        y_old = y[acc]
        t_acc = t_new[acc]
        h_acc = t_acc - t_old
        s.t[acc] = t_acc
        s.y[acc] = y_new[acc]
        s.f[acc] = f_new[acc]

        # dense output at the t_eval points passed by this step: searchsorted(t_eval, t, "right")
        # within the interval, on the flat (non-decreasing) array of all intervals' points
        interval = s.interval[acc]
        passed = np.searchsorted(flat_t_eval, t_acc, side="right") - interval * points
        count = np.minimum(passed, points) - s.pos[acc]
        restart = np.empty((acc.size, n))
        sel = np.nonzero(count > 0)[0]
        if sel.size:
            sel = sel[np.argsort(count[sel], kind="stable")]
            dense = _dense_output(
                KT[acc[sel]], t_old[sel], h_acc[sel], y_old[sel], s.pos[acc[sel]], count[sel],
                interval[sel], t_eval, obs_idx,
            )  # fmt: skip
            fine_col = interval[sel][dense.row] * (points - 1) + dense.col
            observed[s.ids[acc[sel]][dense.row], fine_col] = dense.observed
            restart[sel[dense.end_rows]] = dense.end_states
            s.pos[acc] += count

        finished = t_acc - s.t_bound[acc] >= 0
        if not finished.any():
            continue
        done = acc[finished]
        restart_done = restart[finished]
        coarse[s.ids[done], s.interval[done] + 1] = restart_done
        nonfinite = ~np.isfinite(restart_done).all(axis=1)
        if nonfinite.any():
            i = int(np.nonzero(nonfinite)[0][0])
            raise SimulationError(
                "non-finite state at the end of the interval",
                int(s.ids[done[i]]),
                int(s.interval[done[i]]),
            )
        more = s.interval[done] + 1 < n_intervals
        nxt = done[more]
        if nxt.size:
            k = s.interval[nxt] + 1
            s.interval[nxt] = k
            s.pos[nxt] = 0
            s.t[nxt] = starts[k]
            s.t_bound[nxt] = ends[k]
            y_start = restart_done[more]
            s.y[nxt] = y_start
            w = forcing[s.ids[nxt], k]
            s.forcing[nxt] = w
            f0 = rhs(y_start, s.rates[nxt], w)
            s.f[nxt] = f0
            s.h_abs[nxt] = _initial_step(
                rhs, starts[k], ends[k], y_start, f0, s.rates[nxt], w, rtol, atol
            )
            s.rejected[nxt] = False
        if nxt.size < done.size:
            keep = np.ones(s.ids.size, dtype=bool)
            keep[done[~more]] = False
            s.keep(keep)

    return LockstepResult(
        observed=observed.transpose(0, 2, 1),
        coarse=coarse,
        step_attempts=attempts,
        iterations=iterations,
    )
