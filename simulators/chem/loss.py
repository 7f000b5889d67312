"""The CHEM loss terms of one instance, as the reference computes them (SPEC.md 1.8).

* ``J_dev``: left Riemann sum of ``(Y - y*)^2`` on the fine grid from the point nearest t = 40
  (index 1605, t = 39.9977...) to the second-to-last point, divided by ``tau_1900 - tau_i0``
  (40.0023..., not 40), square root.
* ``J_ctrl``: the reference keeps the submitted vector once per impulse interval and, because of an
  in-place clip, the first copy is the raw (unclipped) vector and the other two the clipped one; with
  NaN counting as 0: ``sqrt((|u_raw|^2 + 2 |clip(u)|^2) / 3 / 8) / 20``. For |u_j| <= 10 this is
  the usual ``sqrt(mean(u^2)) / 20``.

Each instance's sums are taken on their own (never summed across instances), so the terms do not
depend on which other instances are scored with it. :func:`j_dev_rows` and :func:`j_ctrl_rows` do
the same per-row sums for many instances at once (a row-wise reduction runs numpy's summation
loop on each row, exactly as a 1-D ``np.sum``); tests hold them equal to the scalar definitions.
"""

from __future__ import annotations

import math

import numpy as np

from simulators.chem.model import FloatArray

__all__ = [
    "CONTROL_COST_DIVISOR",
    "deviation_start_index",
    "j_ctrl",
    "j_ctrl_rows",
    "j_dev",
    "j_dev_rows",
]

#: the deviation integral starts at the fine-grid point nearest to this time
DEVIATION_START: float = 40.0
#: J_ctrl = sqrt(mean squared control) / CONTROL_COST_DIVISOR
CONTROL_COST_DIVISOR: float = 20.0


def deviation_start_index(fine_grid: FloatArray, start: float = DEVIATION_START) -> int:
    """Index of the fine-grid point closest to ``start`` (1605 for the 2021 grid)."""
    return int(np.argmin(np.abs(fine_grid - start)))


def j_dev(y_fine: FloatArray, target: float, fine_grid: FloatArray, i0: int) -> float:
    """Root of the normalised left Riemann sum of the squared deviation from ``target``."""
    dt = np.diff(fine_grid[i0:])
    deviation = y_fine[i0:-1] - target
    total = float(np.sum(dt * deviation**2))
    return math.sqrt(total / (fine_grid[-1] - fine_grid[i0]))


def j_ctrl(u_raw: FloatArray, clip: tuple[float, float], n_impulse_intervals: int = 3) -> float:
    """Control cost with the 2021 quirk: the first impulse interval counts the unclipped vector.

    ``(|u_raw|^2 + (n - 1) |clip(u)|^2) / n / dim``, square root, over 20, NaN counting as 0:
    evaluated in this order, it reproduces the published final scores to the last bit.
    """
    u = np.asarray(u_raw, dtype=np.float64)
    raw = np.nan_to_num(u, nan=0.0)
    clipped = np.nan_to_num(np.clip(u, clip[0], clip[1]), nan=0.0)
    total = float(np.sum(raw**2)) + (n_impulse_intervals - 1) * float(np.sum(clipped**2))
    return math.sqrt(total / n_impulse_intervals / u.shape[-1]) / CONTROL_COST_DIVISOR


def j_dev_rows(
    y_fine: FloatArray, targets: FloatArray, fine_grid: FloatArray, i0: int
) -> FloatArray:
    """:func:`j_dev` of every row of ``y_fine`` ``(n, n_fine)`` against its target ``(n,)``."""
    dt = np.diff(fine_grid[i0:])
    deviation = y_fine[:, i0:-1] - targets[:, None]
    totals = np.sum(dt * deviation**2, axis=1)
    out: FloatArray = np.sqrt(totals / (fine_grid[-1] - fine_grid[i0]))
    return out


def j_ctrl_rows(
    u_raw: FloatArray, clip: tuple[float, float], n_impulse_intervals: int = 3
) -> FloatArray:
    """:func:`j_ctrl` of every row of ``u_raw`` ``(n, dim)``."""
    u = np.asarray(u_raw, dtype=np.float64)
    raw = np.nan_to_num(u, nan=0.0)
    clipped = np.nan_to_num(np.clip(u, clip[0], clip[1]), nan=0.0)
    total = np.sum(raw**2, axis=1) + (n_impulse_intervals - 1) * np.sum(clipped**2, axis=1)
    out: FloatArray = np.sqrt(total / n_impulse_intervals / u.shape[-1]) / CONTROL_COST_DIVISOR
    return out
