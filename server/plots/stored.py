"""The plots a submission page shows, rendered once by the worker when it records the result and
kept with it (table ``plot_images``), so that a page view never draws a figure.

:func:`page_set` decides which plots a page shows; the worker renders exactly those
(:func:`attach`) into the outcome it records, and the page and the image route read them back
(:func:`stored_keys`, :func:`load`). A result without stored images (recorded before this, copied
into a rerun's result set, or whose plots failed to render) is drawn on its first image request
instead, and plots a reader picks beyond the default set (another trajectory or instance) are
always drawn on request; the API keeps them in its disk cache.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, TypeVar

from sqlalchemy import select
from sqlalchemy.orm import Session

from leaderboard.plots import PLOT_VERSION
from leaderboard.plots.render import ImageFormat
from server.db.models import PlotImage
from server.evaluation.outcome import Outcome, RenderedPlot
from server.plots.data import ItemLike, PlotUnavailableError, render

if TYPE_CHECKING:
    from server.evaluation.job import EvaluationJob

log = logging.getLogger(__name__)

#: plots of every item, in page order
OVERVIEWS = {"robo": ("grid", "timing"), "chem": ("distribution", "controls")}
DETAIL = {"robo": "trajectory", "chem": "instance"}
#: ROBO: the worst trajectories shown in detail (CHEM: the worst instance of each system)
WORST_TRAJECTORIES = 3
PAGE_FORMAT: ImageFormat = "png"


def badness(item: ItemLike) -> float:
    score = item.score
    return math.inf if score is None or not math.isfinite(score) else score


Item = TypeVar("Item", bound=ItemLike)


def default_details(track: str, items: Sequence[Item]) -> list[Item]:
    """The items a page plots in detail: what went worst, so it is in front of the reader."""
    if track == "chem":
        worst: dict[str, Item] = {}
        for r in items:
            if r.system not in worst or badness(r) > badness(worst[r.system]):
                worst[r.system] = r
        return [worst[s] for s in sorted(worst)]
    return sorted(items, key=badness, reverse=True)[:WORST_TRAJECTORIES]


def page_set(track: str, items: Sequence[ItemLike]) -> list[tuple[str, str]]:
    """(kind, item) of every plot a submission page shows by default ("" = every item)."""
    if not items or track not in OVERVIEWS:
        return []
    out = [(kind, "") for kind in OVERVIEWS[track]]
    out += [(DETAIL[track], r.item) for r in default_details(track, items)]
    return out


def render_page_set(job: EvaluationJob, items: Sequence[ItemLike]) -> tuple[RenderedPlot, ...]:
    """The page's plots of a result, as images (those that cannot be drawn are left out)."""
    from server.evaluation.bundles import cached_bundle

    bundle = cached_bundle(str(job.bundle_path), job.bundle_checksum)
    out = []
    for kind, item in page_set(job.track, items):
        try:
            data = render(
                bundle,
                job.track,
                kind,
                items,
                PAGE_FORMAT,
                item or None,
                phase=job.phase,
                budgets=job.budgets,
            )
        except PlotUnavailableError:
            continue  # e.g. no answer times recorded: the page leaves that plot out
        out.append(RenderedPlot(kind, item, PAGE_FORMAT, data, PLOT_VERSION))
    return tuple(out)


def attach(
    outcome: Outcome,
    job: EvaluationJob,
    render: Callable[[EvaluationJob, Sequence[ItemLike]], tuple[RenderedPlot, ...]] | None = None,
) -> Outcome:
    """``outcome`` with its page's plots rendered, and how long that took in its provenance.

    ``render`` draws them (default :func:`render_page_set`, here; the worker draws them in a
    child process, :mod:`server.queue.plot_process`). Never fails the evaluation: a plot that
    cannot be rendered is logged and left to be drawn on request."""
    if not outcome.items:
        return outcome
    started = time.perf_counter()
    try:
        plots = (render or render_page_set)(job, outcome.items)
    except Exception:  # plots are a view of the result, never a reason to lose it
        log.exception("plots of evaluation %s were not rendered", job.evaluation_id)
        return outcome
    seconds = time.perf_counter() - started
    provenance = {
        **outcome.provenance,
        "plots": {"rendered": len(plots), "seconds": round(seconds, 3)},
    }
    return dataclasses.replace(outcome, plots=plots, provenance=provenance)


def stored_keys(session: Session, evaluation_id: int) -> set[tuple[str, str, str]]:
    """(kind, item, fmt) of the current-version images stored for an evaluation."""
    rows = session.execute(
        select(PlotImage.kind, PlotImage.item, PlotImage.fmt).where(
            PlotImage.evaluation_id == evaluation_id, PlotImage.version == PLOT_VERSION
        )
    ).all()
    return {(k, i, f) for k, i, f in rows}


def load(session: Session, evaluation_id: int, kind: str, item: str, fmt: str) -> bytes | None:
    data = session.scalar(
        select(PlotImage.data).where(
            PlotImage.evaluation_id == evaluation_id,
            PlotImage.kind == kind,
            PlotImage.item == item,
            PlotImage.fmt == fmt,
            PlotImage.version == PLOT_VERSION,
        )
    )
    return None if data is None else bytes(data)
