"""CHEM plots: an instance's Y(t) against its target beside the controls submitted for it; the
distribution of J_dev and J_ctrl per system on a log axis beside the zero control's; and every
submitted U1..U8 against the bounds they are clipped to.

Inputs are the worker's per-instance results: J_dev, J_ctrl, the target y*, the submitted
controls and, where kept, Y on the 1901-point fine grid. The scored window of the deviation term
(t in [40, 80], SPEC.md 1.8) is shaded so a participant sees what counts. The zero control (every
U = 0) is the baseline a submission should beat: its Y(t) is drawn under the instance's, its J_dev
beside each system's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from leaderboard.plots.render import (
    BASELINE,
    ERROR,
    LATE,
    LEGEND_PT,
    REALIZED,
    TARGET,
    TICK_PT,
    TITLE_PT,
    WINDOW,
    margins,
    new_figure,
    style,
)

__all__ = [
    "CONTROLS_INCHES",
    "INSTANCE_INCHES",
    "ChemTrace",
    "controls_figure",
    "distribution_figure",
    "distribution_inches",
    "instance_figure",
]

FloatArray = NDArray[np.float64]

SCORED_WINDOW = (40.0, 80.0)
DEFAULT_BOUNDS = (-10.0, 10.0)


@dataclass(frozen=True)
class ChemTrace:
    """One CHEM instance of one evaluation, as plotted. ``y`` is None when curves were not kept;
    ``u`` the submitted controls U1..U8 (NaN = empty), None when not recorded."""

    id: str
    system: str
    target: float
    j_dev: float
    j_ctrl: float
    y: FloatArray | None = None
    u: FloatArray | None = None

    @property
    def loss(self) -> float:
        return self.j_dev + self.j_ctrl


def _fmt(value: float) -> str:
    return f"{value:.4f}" if math.isfinite(value) else "—"


INSTANCE_INCHES = (11.5, 4.2)


def distribution_inches(n_systems: int) -> tuple[float, float]:
    return (11.5, max(3.0, 0.62 * n_systems + 1.5))


CONTROLS_INCHES = (11.5, 4.2)


def instance_figure(
    trace: ChemTrace,
    fine_grid: FloatArray,
    *,
    baseline_y: FloatArray | None = None,
    bounds: tuple[float, float] = DEFAULT_BOUNDS,
) -> Figure:
    """Y(t) on the fine grid with the target y*, the scored window and the zero control's Y(t);
    beside it the submitted U1..U8 against their bounds."""
    fig = new_figure(*INSTANCE_INCHES)
    grid = fig.add_gridspec(1, 2, width_ratios=(2.3, 1.0), wspace=0.28, **margins(fig))
    ax = fig.add_subplot(grid[0, 0])
    ax.axvspan(*SCORED_WINDOW, color=WINDOW, alpha=0.15, lw=0, label="scored window")
    if baseline_y is not None:
        z = np.asarray(baseline_y, dtype=np.float64)
        n = min(len(z), len(fine_grid))
        ax.plot(fine_grid[:n], z[:n], ":", color=BASELINE, lw=1.6, label="zero control")
    if trace.y is not None:
        y = np.asarray(trace.y, dtype=np.float64)
        n = min(len(y), len(fine_grid))
        ax.plot(fine_grid[:n], y[:n], color=REALIZED, lw=1.8, label="Y(t)")
    else:
        ax.text(0.5, 0.5, "Y(t) was not kept for this result", transform=ax.transAxes, ha="center")
    ax.axhline(trace.target, color=TARGET, ls="--", lw=1.5, label=f"target {trace.target:g}")
    ax.set_xlabel("t")
    ax.set_ylabel("Y")
    ax.set_title(
        f"{trace.system} · instance {trace.id} · J_dev {_fmt(trace.j_dev)} + "
        f"J_ctrl {_fmt(trace.j_ctrl)}",
        fontsize=TITLE_PT,
    )
    ax.legend(loc="best", fontsize=LEGEND_PT, frameon=True, framealpha=0.9)
    style(ax)
    bars = fig.add_subplot(grid[0, 1])
    draw_controls(bars, trace.u, bounds)
    return fig


def draw_controls(ax: Axes, u: FloatArray | None, bounds: tuple[float, float]) -> None:
    """One instance's U1..U8 as bars, the bounds dashed; a value beyond a bound is drawn up to the
    bound it is clipped to, hatched, with the submitted value printed."""
    lo, hi = bounds
    names = [f"U{j + 1}" for j in range(8 if u is None else len(u))]
    ax.set_title("controls submitted", fontsize=TITLE_PT)
    if u is None:
        ax.text(0.5, 0.5, "not recorded for this result", transform=ax.transAxes, ha="center")
        ax.set_xticks(range(len(names)), names)
        style(ax, grid=False)
        return
    values = np.asarray(u, dtype=np.float64)
    empty = ~np.isfinite(values)
    shown = np.clip(np.where(empty, 0.0, values), lo, hi)
    clipped = (values < lo) | (values > hi)
    positions = np.arange(len(values))
    ax.bar(positions, shown, color=np.where(clipped, ERROR, REALIZED), width=0.7)
    for k in map(int, np.flatnonzero(clipped)):
        ax.bar(k, shown[k], width=0.7, color="none", edgecolor=LATE, hatch="//", lw=1.0)
        ax.text(k, shown[k], f"{values[k]:g}", ha="center", va="bottom" if shown[k] > 0 else "top",
                fontsize=TICK_PT, color=LATE)  # fmt: skip
    for k in map(int, np.flatnonzero(empty)):
        ax.text(k, 0, "empty", ha="center", va="bottom", fontsize=TICK_PT, rotation=90)
    for bound in bounds:
        ax.axhline(bound, color=LATE, ls="--", lw=1.2)
    ax.axhline(0.0, color=TARGET, lw=0.6)
    ax.set_ylim(lo * 1.25, hi * 1.25)
    ax.set_xticks(positions, names)
    ax.set_ylabel(f"value (clipped to [{lo:g}, {hi:g}])")
    style(ax)


def _positive(values: FloatArray, floor: float) -> FloatArray:
    """Values for a log axis: zeros and tiny values at ``floor`` (labelled as such)."""
    out: FloatArray = np.where(values > floor, values, floor)
    return out


def distribution_figure(
    traces: Sequence[ChemTrace], baseline: Sequence[ChemTrace] | None = None
) -> Figure:
    """Box plots with every instance as a dot, J_dev and J_ctrl side by side on log axes, one row
    per system; the zero control's J_dev per system drawn beside (its J_ctrl is 0)."""
    systems = sorted({t.system for t in traces})
    fig = new_figure(*distribution_inches(len(systems)))
    axes = fig.subplots(
        1,
        2,
        sharey=True,
        gridspec_kw={"wspace": 0.06, **margins(fig, left=1.0, bottom=0.5, top=0.75)},
    )
    positions = np.arange(len(systems), dtype=np.float64)
    everything = np.array(
        [v for t in traces for v in (t.j_dev, t.j_ctrl)] + [t.j_dev for t in baseline or ()],
        dtype=np.float64,
    )
    finite = everything[np.isfinite(everything) & (everything > 0)]
    floor = float(finite.min()) / 3 if finite.size else 1e-6
    rng = np.random.default_rng(0)  # fixed jitter: same image for the same result
    for ax, term, colour in ((axes[0], "j_dev", ERROR), (axes[1], "j_ctrl", REALIZED)):
        data = [
            np.array([getattr(t, term) for t in traces if t.system == s], dtype=np.float64)
            for s in systems
        ]
        values = [_positive(d[np.isfinite(d)], floor) for d in data]
        offset = -0.17 if (baseline and term == "j_dev") else 0.0
        if any(len(d) for d in values):
            ax.boxplot(
                [d if len(d) else np.array([np.nan]) for d in values],
                positions=positions + offset,
                orientation="horizontal",
                widths=0.3 if offset else 0.6,
                showfliers=False,
                medianprops={"color": "#1b1f24"},
            )
        for y, d in zip(positions + offset, values, strict=True):
            ax.plot(d, y + rng.uniform(-0.1, 0.1, len(d)), "o", ms=3, alpha=0.6, color=colour)
        if baseline and term == "j_dev":
            zero = [
                _positive(
                    np.array([t.j_dev for t in baseline if t.system == s], dtype=np.float64),
                    floor,
                )
                for s in systems
            ]
            ax.boxplot(
                [z if len(z) else np.array([np.nan]) for z in zero],
                positions=positions + 0.2,
                orientation="horizontal",
                widths=0.22,
                showfliers=False,
                boxprops={"color": BASELINE},
                whiskerprops={"color": BASELINE},
                capprops={"color": BASELINE},
                medianprops={"color": BASELINE},
            )
            ax.plot([], [], "o", color=colour, label="this submission: one dot per instance")
            ax.plot(
                [], [], "s", color=BASELINE, mfc="none", label="the zero control (grey box below)"
            )
            fig.legend(
                loc="upper left",
                bbox_to_anchor=(0.0, 1.0),
                ncols=2,
                fontsize=LEGEND_PT,
                frameon=False,
            )
        ax.set_xscale("log")
        ax.set_title(
            "J_dev (deviation from the target, t in [40, 80])"
            if term == "j_dev"
            else "J_ctrl (control cost; the zero control's is 0)",
            fontsize=TITLE_PT,
        )
        style(ax)
        ax.grid(True, axis="x", which="both", lw=0.4, alpha=0.4)
    axes[0].set_yticks(positions, systems)
    axes[0].invert_yaxis()
    return fig


def controls_figure(
    traces: Sequence[ChemTrace], bounds: tuple[float, float] = DEFAULT_BOUNDS
) -> Figure:
    """Every submitted U1..U8 (one dot per instance) against the bounds they are clipped to;
    values beyond a bound, and empty values (which count as 0), are counted in the title."""
    fig = new_figure(*CONTROLS_INCHES)
    ax = fig.add_subplot(fig.add_gridspec(1, 1, **margins(fig, bottom=0.5))[0, 0])
    lo, hi = bounds
    rows = [np.asarray(t.u, dtype=np.float64) for t in traces if t.u is not None]
    if not rows:
        ax.text(0.5, 0.5, "the controls were not recorded for this result", ha="center",
                transform=ax.transAxes)  # fmt: skip
        ax.set_axis_off()
        return fig
    table = np.vstack(rows)
    n, m = table.shape
    rng = np.random.default_rng(0)
    outside = 0
    for j in range(m):
        column = table[:, j]
        ok = np.isfinite(column)
        beyond = ok & ((column < lo) | (column > hi))
        outside += int(beyond.sum())
        x = np.asarray(rng.uniform(-0.25, 0.25, n), dtype=np.float64) + float(j)
        ax.plot(x[ok & ~beyond], column[ok & ~beyond], "o", ms=3, alpha=0.5, color=REALIZED)
        ax.plot(x[beyond], column[beyond], "o", ms=4, alpha=0.9, color=ERROR)
    empty = int((~np.isfinite(table)).sum())
    ax.axhspan(lo, hi, color=WINDOW, alpha=0.08, lw=0)
    for bound in bounds:
        ax.axhline(bound, color=LATE, ls="--", lw=1.2)
    finite = table[np.isfinite(table)]
    if finite.size and (finite.min() < lo * 1.5 or finite.max() > hi * 1.5):
        ax.set_yscale("symlog", linthresh=abs(hi))
    ax.set_xticks(range(m), [f"U{j + 1}" for j in range(m)])
    ax.set_ylabel("submitted value (bounds dashed)")
    parts = [f"{n} instances"]
    parts.append(
        f"{outside} values outside [{lo:g}, {hi:g}], clipped" if outside else "all within bounds"
    )
    if empty:
        parts.append(f"{empty} empty (count as 0)")
    ax.set_title("Controls submitted: " + "; ".join(parts), fontsize=TITLE_PT)
    style(ax)
    return fig
