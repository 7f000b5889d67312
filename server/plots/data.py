"""Turns a recorded evaluation into plot inputs and images: item rows (compressed series) plus the
bundle's targets in, :mod:`leaderboard.plots` figures out.

Plot kinds per track:

* ROBO: ``grid`` (thumbnails of every trajectory), ``timing`` (every trajectory's answer time per
  step against the budget) and ``trajectory`` (one, ``item`` = its key: path, error, each control
  component, answer times);
* CHEM: ``distribution`` (J_dev / J_ctrl per system, log axes, beside the zero control),
  ``controls`` (every submitted U1..U8 against the bounds) and ``instance`` (one, ``item`` = its
  ID: Y(t) against the target and the zero control's Y(t), beside its U1..U8).

An item is anything with ``item``, ``system``, ``score``, ``terms`` and ``series`` (a database row,
or the worker's outcome before it is recorded). The series names read here are what
``server.evaluation.run`` stores: ``positions``/``controls``/``answer_ms``/``late`` (ROBO; also
``own_ms``/``platform_ms``, the split of each answer, from a harness that measures it; results
recorded before hold ``answer_s``, read as well) and ``y``/``u`` (CHEM).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from functools import cache
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from leaderboard.plots.chem import (
    CONTROLS_INCHES,
    INSTANCE_INCHES,
    ChemTrace,
    controls_figure,
    distribution_figure,
    distribution_inches,
    instance_figure,
)
from leaderboard.plots.render import ImageFormat, pixels, to_bytes
from leaderboard.plots.robo import (
    ANSWER_TIMES_INCHES,
    TRAJECTORY_INCHES,
    RoboTrace,
    StepTimings,
    answer_times_figure,
    grid_inches,
    thumbnail_grid_figure,
    trajectory_figure,
)
from server.evaluation import series as series_codec
from simulators.bundle import Bundle, ChemTrack
from simulators.chem.model import fine_grid, interval_t_eval
from simulators.names import phase_selector

KINDS: Mapping[str, tuple[str, ...]] = {
    "robo": ("grid", "timing", "trajectory"),
    "chem": ("distribution", "controls", "instance"),
}
ITEM_KINDS = frozenset({"trajectory", "instance"})
#: kinds drawn from every item's series (the others need only the item's terms, or one item)
SERIES_KINDS = frozenset({"grid", "timing", "controls"})
FloatArray = NDArray[np.float64]


class ItemLike(Protocol):
    """What the plots read of one instance or trajectory result."""

    @property
    def item(self) -> str: ...
    @property
    def system(self) -> str: ...
    @property
    def score(self) -> float | None: ...
    @property
    def terms(self) -> Mapping[str, Any]: ...
    @property
    def series(self) -> bytes | None: ...


class PlotUnavailableError(LookupError):
    """The plot cannot be drawn for this result (unknown kind or item, nothing stored)."""


def _array(arrays: Mapping[str, FloatArray], *names: str) -> FloatArray | None:
    for name in names:
        if name in arrays:
            return np.asarray(arrays[name], dtype=np.float64)
    return None


def _term(terms: Mapping[str, Any], *names: str) -> float:
    for name in names:
        value = terms.get(name)
        if isinstance(value, int | float):
            return float(value)
    return math.nan


def decode(row: ItemLike) -> dict[str, FloatArray]:
    return series_codec.decode(row.series) if row.series else {}


def step_budgets(bundle: Bundle, budgets: Mapping[str, Any] | None) -> tuple[float, float]:
    """(later answers', first answer's) budget in seconds: the phase's, else the bundle's."""
    limits = bundle.robo.limits
    chosen = dict(budgets or {})
    step = chosen.get("step_answer_s", limits.step_s)
    first = chosen.get("first_answer_s", limits.first_request_s)
    return float(step), float(first)


def _ms_as_s(arrays: Mapping[str, FloatArray], ms: str, s: str) -> FloatArray | None:
    """The series ``ms`` (milliseconds) in seconds, else the series ``s`` (seconds)."""
    value = _array(arrays, ms)
    return value / 1e3 if value is not None else _array(arrays, s)


def step_timings(
    arrays: Mapping[str, FloatArray], budgets: tuple[float, float]
) -> StepTimings | None:
    """The per-step answer times a trajectory's series holds (None when it holds none), with
    the controller's own and the platform's share of each when the harness recorded them."""
    answer = _ms_as_s(arrays, "answer_ms", "answer_s")
    if answer is None:
        return None
    late = _array(arrays, "late")
    return StepTimings(
        answer_s=answer,
        late=tuple(int(k) for k in late) if late is not None else (),
        step_budget_s=budgets[0],
        first_budget_s=budgets[1],
        controller_s=_ms_as_s(arrays, "own_ms", "controller_s"),
        platform_s=_ms_as_s(arrays, "platform_ms", "platform_s"),
    )


def robo_trace(
    bundle: Bundle, row: ItemLike, budgets: Mapping[str, Any] | None = None
) -> RoboTrace:
    by_key = {t.key: t for t in bundle.robo.trajectories}
    trajectory = by_key.get(row.item) or by_key.get(row.item.removesuffix(".csv"))
    if trajectory is None:
        raise PlotUnavailableError(f"trajectory {row.item!r} is not in the bundle")
    arrays = decode(row)
    n = bundle.robo.n_steps
    positions = _array(arrays, "positions", "position", "ee", "path")
    controls = _array(arrays, "controls", "control", "u")
    system = bundle.robo.system(trajectory.system)
    return RoboTrace(
        key=trajectory.key,
        system=trajectory.system,
        target=trajectory.target,
        positions=positions if positions is not None else np.full((n + 1, 2), np.nan),
        controls=controls if controls is not None else np.full((n, system.control_dim), np.nan),
        loss=row.score,
        dt=float(bundle.robo.timegrid[1] - bundle.robo.timegrid[0]),
        timing=step_timings(arrays, step_budgets(bundle, budgets)),
    )


@cache
def _chem_grid(timegrid: tuple[float, ...], resolution: int) -> FloatArray:
    grid: FloatArray = fine_grid(interval_t_eval(np.array(timegrid), resolution))
    grid.setflags(write=False)
    return grid


def chem_grid(track: ChemTrack) -> FloatArray:
    return _chem_grid(tuple(float(t) for t in track.timegrid), track.fine_resolution)


def chem_trace(bundle: Bundle, row: ItemLike, *, with_curve: bool) -> ChemTrace:
    instance = bundle.chem.instance_by_id.get(row.item)
    target = instance.target if instance is not None else _term(row.terms, "target")
    arrays = decode(row) if row.series else {}
    y = _array(arrays, "y", "Y", "curve") if with_curve else None
    return ChemTrace(
        id=row.item,
        system=row.system,
        target=target,
        j_dev=_term(row.terms, "j_dev", "J_dev", "dev"),
        j_ctrl=_term(row.terms, "j_ctrl", "J_ctrl", "ctrl"),
        y=y,
        u=_array(arrays, "u"),
    )


_zero_lock = threading.Lock()
_zero: dict[tuple[str, str, str], dict[str, ChemTrace]] = {}


def zero_control(bundle: Bundle, phase: str) -> dict[str, ChemTrace]:
    """The zero control's result on every instance of ``phase`` (every U = 0): the baseline the
    CHEM plots draw beside a submission's. Simulated once per process, bundle and phase (about
    half a second), with the scorer the submissions are scored with."""
    from simulators.chem.scoring import score_controls  # the scorer: import it only when needed

    key = (str(bundle.root), bundle.checksum, phase)
    with _zero_lock:
        found = _zero.get(key)
        if found is not None:
            return found
        track = bundle.chem
        zeros = np.zeros((len(track.instances), track.control_dim))
        scored = score_controls(track, zeros, phase_selector(phase), keep_curves=True)
        curves = scored.curves
        out = {
            inst.id: ChemTrace(
                inst.id,
                inst.system,
                bundle.chem.instance_by_id[inst.id].target,
                inst.j_dev,
                inst.j_ctrl,
                None if curves is None else np.asarray(curves[j]),
            )
            for j, inst in enumerate(scored.instances)
        }
        if len(_zero) >= 4:
            _zero.pop(next(iter(_zero)))
        _zero[key] = out
        return out


def chem_bounds(bundle: Bundle) -> tuple[float, float]:
    lo, hi = bundle.chem.control_clip
    return (float(lo), float(hi))


def render(
    bundle: Bundle,
    track: str,
    kind: str,
    rows: Sequence[ItemLike],
    fmt: ImageFormat,
    item: str | None = None,
    *,
    phase: str = "",
    budgets: Mapping[str, Any] | None = None,
) -> bytes:
    """The image of one plot of one evaluation; ``rows`` are its item results (with series)."""
    if kind not in KINDS.get(track, ()):
        raise PlotUnavailableError(f"no plot {kind!r} for track {track!r}")
    if not rows:
        raise PlotUnavailableError("this result has no per-item data")
    if kind in ITEM_KINDS:
        chosen = [r for r in rows if r.item == item]
        if not chosen:
            raise PlotUnavailableError(f"no item {item!r} in this result")
        row = chosen[0]
        if kind == "trajectory":
            return to_bytes(trajectory_figure(robo_trace(bundle, row, budgets)), fmt)
        zero = zero_control(bundle, phase).get(row.item) if phase else None
        return to_bytes(
            instance_figure(
                chem_trace(bundle, row, with_curve=True),
                chem_grid(bundle.chem),
                baseline_y=None if zero is None else zero.y,
                bounds=chem_bounds(bundle),
            ),
            fmt,
        )
    if kind == "grid":
        return to_bytes(thumbnail_grid_figure([robo_trace(bundle, r) for r in rows]), fmt)
    if kind == "timing":
        traces = [robo_trace(bundle, r, budgets) for r in rows]
        timings = [t.timing for t in traces if t.timing is not None]
        if not timings:
            raise PlotUnavailableError("this result has no answer times")
        return to_bytes(answer_times_figure(timings), fmt)
    chem = [chem_trace(bundle, r, with_curve=False) for r in rows]
    if kind == "controls":
        return to_bytes(controls_figure(chem, chem_bounds(bundle)), fmt)
    baseline = list(zero_control(bundle, phase).values()) if phase else None
    return to_bytes(distribution_figure(chem, baseline), fmt)


def size_px(track: str, kind: str, n_items: int, n_systems: int) -> tuple[int, int]:
    """Page size (CSS pixels) of a plot, for the page's ``<img width height>``."""
    if kind == "trajectory":
        return pixels(TRAJECTORY_INCHES)
    if kind == "instance":
        return pixels(INSTANCE_INCHES)
    if kind == "grid":
        return pixels(grid_inches(n_items))
    if kind == "timing":
        return pixels(ANSWER_TIMES_INCHES)
    if kind == "controls":
        return pixels(CONTROLS_INCHES)
    return pixels(distribution_inches(n_systems))
