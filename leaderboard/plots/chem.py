"""CHEM plots: Y(t) against the target for chosen instances, and the distribution of J_dev and
J_ctrl per system.

Inputs are the worker's per-instance results: J_dev, J_ctrl, the target y* and, where kept, Y on
the 1901-point fine grid. The scored window of the deviation term (t in [40, 80], SPEC.md 1.8) is
shaded so a participant sees what counts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from leaderboard.plots.render import ERROR, REALIZED, TARGET, WINDOW, new_figure

FloatArray = NDArray[np.float64]

SCORED_WINDOW = (40.0, 80.0)


@dataclass(frozen=True)
class ChemTrace:
    """One CHEM instance of one evaluation, as plotted. ``y`` is None when curves were not kept."""

    id: str
    system: str
    target: float
    j_dev: float
    j_ctrl: float
    y: FloatArray | None = None

    @property
    def loss(self) -> float:
        return self.j_dev + self.j_ctrl


def _fmt(value: float) -> str:
    return f"{value:.4f}" if math.isfinite(value) else "—"


INSTANCE_INCHES = (6.4, 3.2)


def distribution_inches(n_systems: int) -> tuple[float, float]:
    return (8.0, max(2.4, 0.42 * n_systems + 1.4))


def instance_figure(trace: ChemTrace, fine_grid: FloatArray) -> Figure:
    """Y(t) on the fine grid with the target y* and the scored window."""
    fig = new_figure(*INSTANCE_INCHES)
    ax = fig.add_subplot()
    ax.axvspan(*SCORED_WINDOW, color=WINDOW, alpha=0.15, lw=0, label="scored window")
    if trace.y is not None:
        y = np.asarray(trace.y, dtype=np.float64)
        n = min(len(y), len(fine_grid))
        ax.plot(fine_grid[:n], y[:n], color=REALIZED, lw=1.5, label="Y(t)")
    else:
        ax.text(0.5, 0.5, "Y(t) was not kept for this result", transform=ax.transAxes, ha="center")
    ax.axhline(trace.target, color=TARGET, ls="--", lw=1.4, label=f"target {trace.target:g}")
    ax.set_xlabel("t")
    ax.set_ylabel("Y")
    ax.set_title(
        f"{trace.system} · instance {trace.id[:12]}… · "
        f"J_dev {_fmt(trace.j_dev)} + J_ctrl {_fmt(trace.j_ctrl)}",
        fontsize=9,
    )
    ax.legend(loc="lower right", fontsize=8, frameon=True, framealpha=0.9)
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.tick_params(labelsize=8)
    return fig


def distribution_figure(traces: Sequence[ChemTrace]) -> Figure:
    """Box plots with every instance as a dot: J_dev and J_ctrl side by side, one row per system."""
    systems = sorted({t.system for t in traces})
    fig = new_figure(*distribution_inches(len(systems)))
    axes = fig.subplots(1, 2, sharey=True)
    positions = np.arange(len(systems))
    for ax, term, colour in ((axes[0], "j_dev", ERROR), (axes[1], "j_ctrl", REALIZED)):
        data = [
            np.array([getattr(t, term) for t in traces if t.system == s], dtype=np.float64)
            for s in systems
        ]
        finite = [d[np.isfinite(d)] for d in data]
        if any(len(d) for d in finite):
            ax.boxplot(
                [d if len(d) else np.array([np.nan]) for d in finite],
                positions=positions,
                orientation="horizontal",
                widths=0.6,
                showfliers=False,
                medianprops={"color": "#1b1f24"},
            )
        rng = np.random.default_rng(0)  # fixed jitter: same image for the same result
        for y, d in zip(positions, finite, strict=True):
            ax.plot(d, y + rng.uniform(-0.18, 0.18, len(d)), "o", ms=2.5, alpha=0.6, color=colour)
        ax.set_title("J_dev" if term == "j_dev" else "J_ctrl", fontsize=10)
        ax.grid(True, axis="x", lw=0.4, alpha=0.5)
        ax.tick_params(labelsize=8)
    axes[0].set_yticks(positions, systems)
    axes[0].invert_yaxis()
    return fig
