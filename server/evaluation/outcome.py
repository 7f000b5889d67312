"""What an evaluation produces, as the recording step stores it (verdict, score, per-system and
per-item rows, warnings, bounded log tail, provenance)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from sandbox.verdicts import Verdict


@dataclass(frozen=True)
class SystemOutcome:
    system: str
    score: float | None
    kind: str | None = None
    terms: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ItemOutcome:
    """One CHEM instance or ROBO trajectory; ``series`` is compressed plot data (see series.py)."""

    item: str
    system: str
    score: float | None
    terms: dict[str, Any] = field(default_factory=dict)
    series: bytes | None = None


@dataclass(frozen=True)
class RenderedPlot:
    """One plot image of the result, rendered by the worker (``server.plots.stored``)."""

    kind: str
    item: str  # "" for a plot of every item
    fmt: str
    data: bytes
    version: str


@dataclass(frozen=True)
class Outcome:
    verdict: Verdict
    score: float | None = None
    message: str | None = None
    location: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    systems: tuple[SystemOutcome, ...] = ()
    items: tuple[ItemOutcome, ...] = ()
    warnings: tuple[dict[str, Any], ...] = ()
    log_tail: str | None = None
    provenance: dict[str, Any] = field(default_factory=dict)
    plots: tuple[RenderedPlot, ...] = ()

    @classmethod
    def platform_error(cls, message: str, **provenance: Any) -> Outcome:
        return cls(verdict=Verdict.PLATFORM_ERROR, message=message, provenance=provenance)
