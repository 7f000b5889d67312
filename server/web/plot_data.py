"""Turns a recorded evaluation into plot inputs and images: stored item rows (compressed series)
plus the bundle's targets in, :mod:`leaderboard.plots` figures out, cached on disk per result.

Plot kinds per track:

* ROBO: ``grid`` (thumbnails of every trajectory) and ``trajectory`` (one, ``item`` = its key);
* CHEM: ``distribution`` (J_dev / J_ctrl per system) and ``instance`` (one, ``item`` = its ID).

The series of an item is whatever the worker stored (``server.evaluation.series``); the names
read here are ``positions``/``controls`` (ROBO) and ``y`` (CHEM), with a few spellings accepted.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from functools import cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from leaderboard.plots.chem import (
    INSTANCE_INCHES,
    ChemTrace,
    distribution_figure,
    distribution_inches,
    instance_figure,
)
from leaderboard.plots.render import ImageFormat, pixels, to_bytes
from leaderboard.plots.robo import (
    TRAJECTORY_INCHES,
    RoboTrace,
    grid_inches,
    thumbnail_grid_figure,
    trajectory_figure,
)
from server.db.models import ItemResult
from server.evaluation import series as series_codec
from simulators.bundle import Bundle, ChemTrack
from simulators.chem.model import fine_grid, interval_t_eval

KINDS: Mapping[str, tuple[str, ...]] = {
    "robo": ("grid", "trajectory"),
    "chem": ("distribution", "instance"),
}
ITEM_KINDS = frozenset({"trajectory", "instance"})
FloatArray = NDArray[np.float64]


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


def decode(row: ItemResult) -> dict[str, FloatArray]:
    return series_codec.decode(row.series) if row.series else {}


def robo_trace(bundle: Bundle, row: ItemResult) -> RoboTrace:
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
    )


@cache
def _chem_grid(timegrid: tuple[float, ...], resolution: int) -> FloatArray:
    grid: FloatArray = fine_grid(interval_t_eval(np.array(timegrid), resolution))
    grid.setflags(write=False)
    return grid


def chem_grid(track: ChemTrack) -> FloatArray:
    return _chem_grid(tuple(float(t) for t in track.timegrid), track.fine_resolution)


def chem_trace(bundle: Bundle, row: ItemResult, *, with_curve: bool) -> ChemTrace:
    instance = bundle.chem.instance_by_id.get(row.item)
    target = instance.target if instance is not None else _term(row.terms, "target")
    y = _array(decode(row), "y", "Y", "curve") if with_curve else None
    return ChemTrace(
        id=row.item,
        system=row.system,
        target=target,
        j_dev=_term(row.terms, "j_dev", "J_dev", "dev"),
        j_ctrl=_term(row.terms, "j_ctrl", "J_ctrl", "ctrl"),
        y=y,
    )


def render(
    bundle: Bundle,
    track: str,
    kind: str,
    rows: Sequence[ItemResult],
    fmt: ImageFormat,
    item: str | None = None,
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
            return to_bytes(trajectory_figure(robo_trace(bundle, row)), fmt)
        return to_bytes(
            instance_figure(chem_trace(bundle, row, with_curve=True), chem_grid(bundle.chem)), fmt
        )
    if kind == "grid":
        return to_bytes(thumbnail_grid_figure([robo_trace(bundle, r) for r in rows]), fmt)
    return to_bytes(
        distribution_figure([chem_trace(bundle, r, with_curve=False) for r in rows]), fmt
    )


def size_px(track: str, kind: str, n_items: int, n_systems: int) -> tuple[int, int]:
    """Pixel size of a plot's PNG, for the page's ``<img width height>``."""
    if kind == "trajectory":
        return pixels(TRAJECTORY_INCHES)
    if kind == "instance":
        return pixels(INSTANCE_INCHES)
    if kind == "grid":
        return pixels(grid_inches(n_items))
    return pixels(distribution_inches(n_systems))
