"""ROBO plots: a trajectory's target and realized end-effector path, its tracking error, each
control component and each step's answer time over time; a thumbnail grid of every trajectory of
an evaluation; and every trajectory's answer times per step against the budget.

Inputs are arrays exactly as the worker records them: target (T+1, 2) from the bundle, realized
positions (T+1, 2), controls (T, p) and answer times (T,). A trajectory that ended early (timeout,
crash) has fewer finite rows; plots show what exists and never fail on NaN.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from numpy.typing import NDArray

from leaderboard.plots.render import (
    BASELINE,
    EFFORT,
    ERROR,
    LATE,
    LEGEND_PT,
    REALIZED,
    TARGET,
    TICK_PT,
    TITLE_PT,
    margins,
    new_figure,
    style,
)

__all__ = [
    "ANSWER_TIMES_INCHES",
    "TRAJECTORY_INCHES",
    "RoboTrace",
    "StepTimings",
    "answer_times_figure",
    "control_effort",
    "grid_inches",
    "grid_shape",
    "short_label",
    "thumbnail_grid_figure",
    "tracking_error",
    "trajectory_figure",
]

FloatArray = NDArray[np.float64]

#: A trajectory loss at or above this is flagged in the grid (the zero controller scores 100).
BAD_LOSS = 50.0


@dataclass(frozen=True)
class StepTimings:
    """How long one trajectory's answers took, step by step, as the harness measured them.

    ``answer_s`` is request sent -> answer received (the budget itself for a late step, whose
    answer was replaced by zero control); ``late`` lists those steps. ``controller_s`` and
    ``platform_s`` split each answer into the controller's own computing and the platform's part
    (transport, scheduling) when the evaluation recorded them; without them the plot shows the
    answer time alone.
    """

    answer_s: FloatArray
    late: tuple[int, ...] = ()
    step_budget_s: float = 0.08
    first_budget_s: float = 16.0
    controller_s: FloatArray | None = None
    platform_s: FloatArray | None = None

    @property
    def split(self) -> bool:
        return self.controller_s is not None and self.platform_s is not None

    def budget_s(self) -> FloatArray:
        """The budget of each step: the first answer's, then the later answers'."""
        budget = np.full(len(self.answer_s), self.step_budget_s)
        if len(budget):
            budget[0] = self.first_budget_s
        return budget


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
    timing: StepTimings | None = None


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


#: one colour per control component (Okabe-Ito, then greys), distinguishable without the legend
COMPONENT_COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000")


TRAJECTORY_INCHES = (11.5, 6.6)


def trajectory_figure(trace: RoboTrace) -> Figure:
    """Workspace path (target dashed, realized solid) beside the tracking error, every control
    component over time and, when recorded, each step's answer time against its budget."""
    fig = new_figure(*TRAJECTORY_INCHES)
    grid = fig.add_gridspec(
        3, 2, width_ratios=(1.0, 1.7), wspace=0.22, hspace=0.12, **margins(fig, top=0.4)
    )
    path = fig.add_subplot(grid[:, 0])
    err = fig.add_subplot(grid[0, 1])
    ctl = fig.add_subplot(grid[1, 1], sharex=err)

    target, positions = _as_2d(trace.target, 2), _as_2d(trace.positions, 2)
    path.plot(target[:, 0], target[:, 1], "--", color=TARGET, lw=1.8, label="target")
    path.plot(positions[:, 0], positions[:, 1], "-", color=REALIZED, lw=1.8, label="realized")
    path.plot(target[:1, 0], target[:1, 1], "o", color=TARGET, ms=5, label="start")
    path.set_aspect("equal", adjustable="box")
    path.set_xlabel("x [m]")
    path.set_ylabel("y [m]")
    path.set_title(f"{trace.key} · {loss_text(trace.loss)}", fontsize=TITLE_PT)
    path.legend(loc="best", fontsize=LEGEND_PT, frameon=True, framealpha=0.9)
    _limit_to_target(path, target, positions)

    error = tracking_error(trace)
    t = np.arange(len(error)) * trace.dt
    err.plot(t, error, color=ERROR, lw=1.5)
    err.set_ylabel("tracking error [m]")
    err.tick_params(labelbottom=False)
    err.set_ylim(bottom=0)

    controls = _as_2d(trace.controls)
    if controls.size:
        steps = np.arange(len(controls) + 1) * trace.dt
        for j in range(controls.shape[1]):
            colour = COMPONENT_COLOURS[j % len(COMPONENT_COLOURS)]
            ctl.stairs(
                controls[:, j], steps, color=colour, lw=1.4, label=f"u{j + 1}", baseline=None
            )
        ctl.axhline(0.0, color=TARGET, lw=0.6)
        ctl.legend(
            loc="upper right", fontsize=LEGEND_PT, ncols=min(controls.shape[1], 4), frameon=True
        )
    ctl.set_ylabel("control u")
    ctl.tick_params(labelbottom=False)
    answers = fig.add_subplot(grid[2, 1], sharex=err)
    if trace.timing is not None:
        draw_step_timing(answers, trace.timing, dt=trace.dt, legend=True)
    else:
        answers.text(0.5, 0.5, "answer times were not recorded for this result",
                     transform=answers.transAxes, ha="center", va="center")  # fmt: skip
        answers.set_ylabel("answer [ms]")
    answers.set_xlabel("t [s]")
    for ax in (path, err, ctl, answers):
        style(ax)
    return fig


def draw_step_timing(
    ax: Axes, timing: StepTimings, *, dt: float = 0.01, legend: bool = True
) -> None:
    """One trajectory's answer time per step (ms, log scale) against the budgets, late steps
    marked; with the recorded split, the controller's own time and the platform's as well."""
    answer = np.asarray(timing.answer_s, dtype=np.float64) * 1e3
    if answer.size == 0:
        ax.text(0.5, 0.5, "no answer times recorded", transform=ax.transAxes, ha="center")
        return
    t = np.arange(len(answer)) * dt
    floor = 1e-3  # ms: a log axis cannot show zero
    ax.plot(t, np.maximum(answer, floor), color=REALIZED, lw=1.2, label="answer time")
    if timing.split and timing.controller_s is not None and timing.platform_s is not None:
        own = np.asarray(timing.controller_s, dtype=np.float64) * 1e3
        platform = np.asarray(timing.platform_s, dtype=np.float64) * 1e3
        ax.plot(t, np.maximum(own, floor), color=EFFORT, lw=1.0, label="controller's own")
        ax.plot(t, np.maximum(platform, floor), color=BASELINE, lw=1.0, label="platform")
    ax.axhline(timing.step_budget_s * 1e3, color=LATE, ls="--", lw=1.2)
    ax.text(
        t[-1],
        timing.step_budget_s * 1e3,
        f" budget {timing.step_budget_s * 1e3:g} ms",
        color=LATE,
        fontsize=TICK_PT,
        va="bottom",
        ha="right",
    )
    late = [k for k in timing.late if 0 <= k < len(answer)]
    if late:
        ax.plot(
            t[late],
            np.maximum(answer[late], floor),
            "x",
            color=LATE,
            ms=8,
            mew=2,
            label=f"late ({len(late)}): zero control",
        )
    ax.set_yscale("log")
    top = max(float(np.nanmax(answer)), timing.step_budget_s * 1e3) * 3
    low = max(float(np.nanmin(np.maximum(answer, floor))) / 3, floor)
    ax.set_ylim(low, top)
    ax.set_ylabel("answer [ms]")
    if legend:
        ax.legend(loc="upper left", fontsize=LEGEND_PT, ncols=3, frameon=True, framealpha=0.9)


ANSWER_TIMES_INCHES = (11.5, 4.2)


def answer_times_figure(timings: Sequence[StepTimings], *, dt: float = 0.01) -> Figure:
    """Every trajectory's answer time per step at once: the median and the slowest over the
    trajectories at each step, the range between the fastest and the slowest shaded, the budget,
    and each late step marked where it happened."""
    fig = new_figure(*ANSWER_TIMES_INCHES)
    ax = fig.add_subplot(fig.add_gridspec(1, 1, **margins(fig, bottom=0.7, top=0.8))[0, 0])
    usable = [tm for tm in timings if len(tm.answer_s)]
    if not usable:
        ax.text(0.5, 0.5, "no answer times recorded", transform=ax.transAxes, ha="center")
        ax.set_axis_off()
        return fig
    steps = max(len(tm.answer_s) for tm in usable)
    table = np.full((len(usable), steps), np.nan)
    for i, tm in enumerate(usable):
        table[i, : len(tm.answer_s)] = np.asarray(tm.answer_s, dtype=np.float64) * 1e3
    floor = 1e-3
    table = np.maximum(table, floor)
    t = np.arange(steps)
    with np.errstate(all="ignore"):
        lo, mid, hi = np.nanmin(table, 0), np.nanmedian(table, 0), np.nanmax(table, 0)
    ax.fill_between(t, lo, hi, color=REALIZED, alpha=0.15, lw=0, label="fastest to slowest")
    ax.plot(t, mid, color=REALIZED, lw=1.4, label="median")
    ax.plot(t, hi, color=REALIZED, lw=0.8, alpha=0.7, label="slowest")
    if all(tm.split for tm in usable):
        own = np.full((len(usable), steps), np.nan)
        for i, tm in enumerate(usable):
            assert tm.controller_s is not None
            own[i, : len(tm.controller_s)] = np.asarray(tm.controller_s) * 1e3
        with np.errstate(all="ignore"):
            ax.plot(
                t,
                np.maximum(np.nanmedian(own, 0), floor),
                color=EFFORT,
                lw=1.2,
                label="controller's own (median)",
            )
    budget = usable[0].step_budget_s * 1e3
    ax.axhline(budget, color=LATE, ls="--", lw=1.2)
    ax.text(1, budget, f"budget {budget:g} ms", color=LATE, fontsize=TICK_PT, va="bottom")
    late_x, late_y = [], []
    for i, tm in enumerate(usable):
        for k in tm.late:
            if 0 <= k < steps:
                late_x.append(k)
                late_y.append(table[i, k])
    if late_x:
        ax.plot(
            late_x,
            late_y,
            "x",
            color=LATE,
            ms=8,
            mew=2,
            label=f"late steps ({len(late_x)}): zero control",
        )
    ax.set_yscale("log")
    ax.set_ylim(max(float(np.nanmin(lo)) / 3, floor), max(float(np.nanmax(hi)), budget) * 3)
    ax.set_xlim(0, steps - 1)
    ax.set_xlabel(
        "step (0.01 s each; step 0 includes the controller's start-up, budget "
        f"{usable[0].first_budget_s:g} s)"
    )
    ax.set_ylabel("answer time [ms]")
    ax.set_title(
        f"Answer time per step over {len(usable)} trajectories", fontsize=TITLE_PT, loc="left"
    )
    ax.legend(
        loc="lower right", bbox_to_anchor=(1.0, 1.0), fontsize=LEGEND_PT, ncols=2, frameon=False
    )
    style(ax)
    return fig


def _limit_to_target(ax: Axes, target: FloatArray, positions: FloatArray) -> None:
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
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)


def short_label(trace: RoboTrace) -> str:
    """``gd-beet 004`` for ``great-devious-beetle_004``: fits a thumbnail, still unambiguous."""
    system, _, repetition = trace.key.rpartition("_")
    words = (system or trace.system).split("-")
    if len(words) < 2:
        return trace.key
    return f"{''.join(w[:1] for w in words[:-1])}-{words[-1][:4]} {repetition}".strip()


def grid_shape(n: int, max_columns: int = 15) -> tuple[int, int]:
    """(rows, columns) of a thumbnail grid for ``n`` cells, roughly 16:10."""
    if n <= 0:
        return (1, 1)
    columns = min(max_columns, max(1, math.ceil(math.sqrt(n * 1.6))))
    return (math.ceil(n / columns), columns)


def grid_inches(n: int) -> tuple[float, float]:
    """Figure size of the thumbnail grid for ``n`` trajectories (so pages can size the <img>)."""
    rows, columns = grid_shape(n)
    cell = GRID_CELL_INCHES
    return (max(6.0, columns * cell), max(1.2, rows * cell * 1.1 + 0.1))


#: a thumbnail's width: 15 of them fill the pages' 1,150 px column
GRID_CELL_INCHES = 0.76
GRID_TEXT_PT = 7.5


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
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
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
        ax.text(col + 0.06, row * 1.1 + 0.17, name, fontsize=GRID_TEXT_PT, color=colour)
        loss = "—" if trace.loss is None or not math.isfinite(trace.loss) else f"{trace.loss:.1f}"
        ax.text(col + 0.94, row * 1.1 + 1.04, loss, fontsize=GRID_TEXT_PT, color=colour, ha="right")
    ax.add_collection(LineCollection(target_lines, colors=TARGET, linewidths=0.6, linestyles="--"))
    ax.add_collection(LineCollection(realized_lines, colors=REALIZED, linewidths=0.8))
    return fig
