"""A CHEM oracle: the control that minimises one instance's loss, knowing the hidden truth.

SPEC.md defines an oracle for ROBO only (2.11). For the sanity report a CHEM edition needs the
same kind of reference, "what a participant who knew X0 and the rates could score", so this module
minimises each instance's ``J_dev + J_ctrl`` (SPEC.md 1.8) over ``u`` in the control box, with the
scorer's own simulation. Every instance starts from the best of zero, the control that made its
target (rules 0 and 1) and a few fixed controls (:data:`START_PATTERNS`), then takes a few damped Gauss-Newton steps on the deviation (finite
differences with step :data:`FD_STEP`, large enough to see through the adaptive solver's step
pattern) with the control cost's weight re-balanced by iteratively reweighted least squares; a
step is kept only where it lowers the simulated loss (one step per damping of :data:`DAMPING`
is tried, the best kept). The result is
an upper bound on the best achievable loss, usually within a few per cent of it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np

from simulators.bundle import ChemTrack, FloatArray
from simulators.chem.loss import (
    CONTROL_COST_DIVISOR,
    deviation_start_index,
    j_ctrl_rows,
    j_dev_rows,
)
from simulators.chem.model import IntArray, fine_grid, interval_t_eval
from simulators.editions.chem_recipe import simulate

__all__ = ["chem_oracle"]

FD_STEP: Final = 0.05
#: Levenberg-Marquardt damping tried each iteration, relative to the mean curvature
DAMPING: Final = (1e-4, 1e-3, 1e-2, 1e-1, 1.0)
IRLS_ROUNDS: Final = 5
#: further starting points tried for every instance: 2021's target impulse [0,0,0,0,s,s,-s,-s]
#: and the cheap inputs U1..U4 at a few strengths, and fixed pseudo-random controls
START_PATTERNS: Final = tuple(
    s * np.array(v, dtype=np.float64)
    for v in ([0, 0, 0, 0, 1, 1, -1, -1], [1, 1, 1, 1, 0, 0, 0, 0], [1, 1, -1, -1, 0, 0, 0, 0])
    for s in (-4.0, -1.5, 1.5, 4.0)
) + tuple(np.random.RandomState(2021).normal(0.0, 2.0, (6, 8)))


@dataclass(frozen=True)
class ChemOracle:
    """The controls found, ``(n, 8)`` aligned with the instances asked for, and their loss terms."""

    controls: FloatArray
    j_dev: FloatArray
    j_ctrl: FloatArray


class _Problem:
    def __init__(self, track: ChemTrack, x0: FloatArray, rates: FloatArray, targets: FloatArray):
        self.track, self.x0, self.rates, self.targets = track, x0, rates, targets
        self.grid = fine_grid(interval_t_eval(track.timegrid, track.fine_resolution))
        self.i0 = deviation_start_index(self.grid)
        dt = np.diff(self.grid[self.i0 :])
        self.weights = np.sqrt(dt / (self.grid[-1] - self.grid[self.i0]))

    def y(self, controls: FloatArray, rows: IntArray) -> FloatArray:
        idx = np.asarray(rows, dtype=np.intp)
        result = simulate(self.track, self.x0[idx], self.rates[idx], controls)
        out: FloatArray = result.observed[:, 0, :]
        return out

    def losses(
        self, y: FloatArray, controls: FloatArray, rows: IntArray
    ) -> tuple[FloatArray, FloatArray]:
        idx = np.asarray(rows, dtype=np.intp)
        dev = j_dev_rows(y, self.targets[idx], self.grid, self.i0)
        ctrl = j_ctrl_rows(controls, self.track.control_clip, self.track.n_impulse_intervals)
        return dev, ctrl

    def residual(self, y: FloatArray, rows: IntArray) -> FloatArray:
        idx = np.asarray(rows, dtype=np.intp)
        out: FloatArray = self.weights * (y[:, self.i0 : -1] - self.targets[idx, None])
        return out


def chem_oracle(
    track: ChemTrack,
    x0: FloatArray,
    rates: FloatArray,
    targets: FloatArray,
    starts: FloatArray,
    *,
    iterations: int = 6,
) -> ChemOracle:
    """Minimise every instance's loss (rows of ``x0``, ``rates``, ``targets``) starting from the
    better of zero and ``starts`` (NaN rows: no known control)."""
    n = len(x0)
    problem = _Problem(track, x0, rates, targets)
    lo, hi = track.control_clip
    rows = np.arange(n)
    known = np.asarray(np.isfinite(starts).all(axis=1), dtype=bool)
    candidates = [
        np.zeros((n, 8)),
        np.where(known[:, None], np.nan_to_num(starts), 0.0),
        *(np.tile(pattern, (n, 1)) for pattern in START_PATTERNS),
    ]
    trial = np.concatenate(candidates)
    trial_rows = np.tile(rows, len(candidates))
    t_dev, t_ctrl = problem.losses(problem.y(trial, trial_rows), trial, trial_rows)
    best_u, best_dev, best_ctrl = candidates[0], t_dev[:n], t_ctrl[:n]
    for k in range(1, len(candidates)):
        part = slice(k * n, (k + 1) * n)
        better = t_dev[part] + t_ctrl[part] < best_dev + best_ctrl
        best_u = np.where(better[:, None], trial[part], best_u)
        best_dev = np.where(better, t_dev[part], best_dev)
        best_ctrl = np.where(better, t_ctrl[part], best_ctrl)
    weight = 1.0 / (CONTROL_COST_DIVISOR * np.sqrt(8.0))
    for _ in range(iterations):
        u = best_u
        y0 = problem.y(u, rows)
        a = problem.residual(y0, rows)  # (n, window)
        perturbed = np.repeat(u, 8, axis=0) + FD_STEP * np.tile(np.eye(8), (n, 1))
        y_fd = problem.y(perturbed, np.repeat(rows, 8))
        g = (problem.residual(y_fd, np.repeat(rows, 8)).reshape(n, 8, -1) - a[:, None, :]) / FD_STEP
        jac = np.transpose(g, (0, 2, 1))  # (n, window, 8)
        gtg = jac.transpose(0, 2, 1) @ jac
        gta = np.einsum("nwk,nw->nk", jac, a)
        scale = np.trace(gtg, axis1=1, axis2=2) / 8
        steps = []
        for damping in DAMPING:
            delta = np.zeros((n, 8))
            for _ in range(IRLS_ROUNDS):
                res = np.linalg.norm(a + np.einsum("nwk,nk->nw", jac, delta), axis=1)
                size = np.maximum(np.linalg.norm(u + delta, axis=1), 1e-6)
                mu = np.maximum(weight * res / size, 1e-12)
                lhs = gtg + (mu + damping * scale)[:, None, None] * np.eye(8)
                delta = -np.linalg.solve(lhs, (gta + mu[:, None] * u)[:, :, None])[:, :, 0]
            steps.append(np.clip(u + delta, lo, hi))
        trial = np.concatenate(steps)
        trial_rows = np.tile(rows, len(steps))
        t_dev, t_ctrl = problem.losses(problem.y(trial, trial_rows), trial, trial_rows)
        for k in range(len(steps)):
            part = slice(k * n, (k + 1) * n)
            better = t_dev[part] + t_ctrl[part] < best_dev + best_ctrl
            best_u = np.where(better[:, None], trial[part], best_u)
            best_dev = np.where(better, t_dev[part], best_dev)
            best_ctrl = np.where(better, t_ctrl[part], best_ctrl)
    return ChemOracle(best_u, best_dev, best_ctrl)
