"""ROBO plots: a trajectory's target and realized end-effector path, its tracking error and control
effort over time, and a thumbnail grid of every trajectory of an evaluation.

Inputs are arrays exactly as the worker records them: target (T+1, 2) from the bundle, realized
positions (T+1, 2) and controls (T, p). A trajectory that ended early (timeout, crash) has fewer
finite rows; plots show what exists and never fail on NaN.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from numpy.typing import NDArray

from leaderboard.plots.render import EFFORT, ERROR, REALIZED, TARGET, new_figure

FloatArray = NDArray[np.float64]

#: A trajectory loss at or above this is flagged in the grid (the zero controller scores 100).
BAD_LOSS = 50.0


@dataclass(frozen=True)
class RoboTrace:
    """One trajectory of one evaluation, as plotted."""

    key: str  # e.g. "great-bipedal-bumblebee_000"
    system: str
    target: FloatArray  # (T+1, 2)
    positions: FloatArray  # (T+1, 2), NaN where not simulated
    controls: FloatArray  # (T, p), NaN where no control was received
    loss: float | None = None
    dt: float = 0.01


def _as_2d(values: FloatArray, columns: int | None = None) -> FloatArray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr.reshape(-1, 1) if columns in (None, 1) else arr.reshape(-1, columns)
    return arr


def tracking_error(trace: RoboTrace) -> FloatArray:
    """Euclidean distance between realized and target position at each grid point (NaN if unknown)."""
    target, positions = _as_2d(trace.target, 2), _as_2d(trace.positions, 2)
    n = min(len(target), len(positions))
    out = np.full(len(target), np.nan)
    out[:n] = np.hypot(*(positions[:n] - target[:n]).T)
    return out


def control_effort(trace: RoboTrace) -> FloatArray:
    """Euclidean norm of the control vector at each step (NaN where no control was received)."""
    controls = _as_2d(trace.controls)
    if controls.size == 0:
        return np.zeros(0)
    effort: FloatArray = np.sqrt(np.sum(controls * controls, axis=1))
    return effort


def loss_text(loss: float | None) -> str:
    if loss is None or not math.isfinite(loss):
        return "loss —"
    return f"loss {loss:.3f}"


TRAJECTORY_INCHES = (9.0, 3.6)


def trajectory_figure(trace: RoboTrace) -> Figure:
    """Workspace path (target dashed, realized solid) beside error and effort over time."""
    fig = new_figure(*TRAJECTORY_INCHES)
    grid = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.35))
    path = fig.add_subplot(grid[:, 0])
    err = fig.add_subplot(grid[0, 1])
    eff = fig.add_subplot(grid[1, 1], sharex=err)

    target, positions = _as_2d(trace.target, 2), _as_2d(trace.positions, 2)
    path.plot(target[:, 0], target[:, 1], "--", color=TARGET, lw=1.6, label="target")
    path.plot(positions[:, 0], positions[:, 1], "-", color=REALIZED, lw=1.6, label="realized")
    path.plot(target[:1, 0], target[:1, 1], "o", color=TARGET, ms=4)
    path.set_aspect("equal", adjustable="box")
    path.set_xlabel("x [m]")
    path.set_ylabel("y [m]")
    path.set_title(f"{trace.key} · {loss_text(trace.loss)}", fontsize=10)
    path.legend(loc="best", fontsize=8, frameon=False)
    _limit_to_target(path, target, positions)

    error = tracking_error(trace)
    t = np.arange(len(error)) * trace.dt
    err.plot(t, error, color=ERROR, lw=1.4)
    err.set_ylabel("tracking error [m]", fontsize=9)
    err.tick_params(labelbottom=False)
    err.set_ylim(bottom=0)

    effort = control_effort(trace)
    if effort.size:
        steps = np.arange(len(effort) + 1) * trace.dt
        eff.stairs(effort, steps, color=EFFORT, lw=1.4)
    eff.set_ylabel("‖u‖", fontsize=9)
    eff.set_xlabel("t [s]")
    eff.set_ylim(bottom=0)
    for ax in (path, err, eff):
        ax.grid(True, lw=0.4, alpha=0.5)
        ax.tick_params(labelsize=8)
    return fig


def _limit_to_target(ax: object, target: FloatArray, positions: FloatArray) -> None:
    """Keep the target readable when the realized path flies off: limit the view to a margin around
    the target, widened to include the realized path only while it stays reasonably close."""
    finite = np.isfinite(positions).all(axis=1)
    lo, hi = target.min(axis=0), target.max(axis=0)
    span = max(float((hi - lo).max()), 0.05)
    if finite.any():
        plo, phi = positions[finite].min(axis=0), positions[finite].max(axis=0)
        lo = np.maximum(np.minimum(lo, plo), lo - 1.5 * span)
        hi = np.minimum(np.maximum(hi, phi), hi + 1.5 * span)
    pad = 0.08 * max(float((hi - lo).max()), 0.05)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)  # type: ignore[attr-defined]
    ax.set_ylim(lo[1] - pad, hi[1] + pad)  # type: ignore[attr-defined]


def short_label(trace: RoboTrace) -> str:
    """``gd-beet 004`` for ``great-devious-beetle_004``: fits a thumbnail, still unambiguous."""
    system, _, repetition = trace.key.rpartition("_")
    words = (system or trace.system).split("-")
    if len(words) < 2:
        return trace.key
    return f"{''.join(w[:1] for w in words[:-1])}-{words[-1][:4]} {repetition}".strip()


def grid_shape(n: int, max_columns: int = 16) -> tuple[int, int]:
    """(rows, columns) of a thumbnail grid for ``n`` cells, roughly 16:10."""
    if n <= 0:
        return (1, 1)
    columns = min(max_columns, max(1, math.ceil(math.sqrt(n * 1.6))))
    return (math.ceil(n / columns), columns)


def grid_inches(n: int) -> tuple[float, float]:
    """Figure size of the thumbnail grid for ``n`` trajectories (so pages can size the <img>)."""
    rows, columns = grid_shape(n)
    cell = 0.78
    return (max(6.0, columns * cell), max(1.2, rows * cell * 1.05 + 0.3))


def _normalised(
    target: FloatArray, positions: FloatArray
) -> tuple[FloatArray, FloatArray, float, FloatArray]:
    """Both paths mapped into the unit square around the target (centre, scale shared)."""
    lo, hi = target.min(axis=0), target.max(axis=0)
    centre = (lo + hi) / 2
    scale = max(float((hi - lo).max()), 1e-3) * 1.6
    t = (target - centre) / scale + 0.5
    p = (positions - centre) / scale + 0.5
    return t, np.clip(p, -0.02, 1.02), scale, centre


def thumbnail_grid_figure(traces: Sequence[RoboTrace]) -> Figure:
    """Every trajectory as a small cell: target dashed, realized solid, loss printed, bad ones framed.

    One Axes for the whole grid (cells are offsets, not subplots), so 240 trajectories render in
    well under a second.
    """
    rows, columns = grid_shape(len(traces))
    fig = new_figure(*grid_inches(len(traces)))
    ax = fig.add_subplot()
    ax.set_xlim(0, columns)
    ax.set_ylim(rows * 1.1, 0)
    ax.set_axis_off()
    target_lines, realized_lines = [], []
    for index, trace in enumerate(traces):
        row, col = divmod(index, columns)
        x0, y0 = col + 0.05, row * 1.1 + 0.22
        target, positions = _as_2d(trace.target, 2), _as_2d(trace.positions, 2)
        t, p, _, _ = _normalised(target, positions)
        target_lines.append(np.column_stack([x0 + t[:, 0] * 0.9, y0 + (1 - t[:, 1]) * 0.85]))
        finite = np.isfinite(p).all(axis=1)
        if finite.any():
            q = p[finite]
            realized_lines.append(np.column_stack([x0 + q[:, 0] * 0.9, y0 + (1 - q[:, 1]) * 0.85]))
        bad = trace.loss is None or not math.isfinite(trace.loss) or trace.loss >= BAD_LOSS
        ax.add_patch(
            Rectangle(
                (col + 0.02, row * 1.1 + 0.02),
                0.96,
                1.06,
                facecolor="#fdecec" if bad else "#f7f9fb",
                edgecolor="#a4161a" if bad else "#c9ced6",
                linewidth=1.4 if bad else 0.6,
            )
        )
        name = short_label(trace)
        colour = "#7d1014" if bad else "#1b1f24"
        ax.text(col + 0.06, row * 1.1 + 0.15, name, fontsize=5.5, color=colour)
        loss = "—" if trace.loss is None or not math.isfinite(trace.loss) else f"{trace.loss:.1f}"
        ax.text(col + 0.94, row * 1.1 + 1.04, loss, fontsize=5.5, color=colour, ha="right")
    ax.add_collection(LineCollection(target_lines, colors=TARGET, linewidths=0.6, linestyles="--"))
    ax.add_collection(LineCollection(realized_lines, colors=REALIZED, linewidths=0.8))
    return fig
