"""The submission page as data: state and progress, verdict and where, per-system table, warnings,
log tail, provenance and plots.

``private`` parts (log tail, warnings, provenance, file name) are filled only for the submitting
team and organizers; a hidden score is ``None`` with ``score_hidden`` set, never a number the
template is trusted to leave out.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime

from leaderboard.timing_table import TimingTable

__all__ = [
    "Actions",
    "Choice",
    "Fact",
    "FactGroup",
    "Picker",
    "PlotImage",
    "SubmissionPage",
    "SystemLine",
    "WarningLine",
]

ACTIVE_STATES = frozenset({"queued", "running"})


@dataclass(frozen=True)
class SystemLine:
    """One row of the per-system table: the system's score and its terms (in ``term_labels`` order)."""

    name: str
    kind: str
    score: float | None
    terms: tuple[float | None, ...] = ()
    items: int | None = None


@dataclass(frozen=True)
class WarningLine:
    rule: str
    message: str
    count: int = 1
    where: str = ""


@dataclass(frozen=True)
class PlotImage:
    """One ``<img>`` of a plot; ``width``/``height`` are the rendered pixel size (no layout shift)."""

    url: str
    alt: str
    caption: str
    width: int
    height: int
    wide: bool = False
    svg_url: str = ""


@dataclass(frozen=True)
class Fact:
    """One line of a submission's provenance; ``note`` explains it where it needs explaining."""

    label: str
    value: str
    note: str = ""


@dataclass(frozen=True)
class FactGroup:
    title: str
    facts: tuple[Fact, ...]


@dataclass(frozen=True)
class Actions:
    """What the viewer may do with the submission from its page (empty: nothing)."""

    cancel: bool = False  # stop its evaluation (the team while it waits or runs; organizers)
    organizer: bool = False  # organizers: cancel with or without refund, disqualify, rerun
    disqualified: bool = False

    @property
    def any(self) -> bool:
        return self.cancel or self.organizer


@dataclass(frozen=True)
class Choice:
    value: str
    label: str


@dataclass(frozen=True)
class Picker:
    """A GET form choosing which trajectory or instance to plot in detail (works without JS)."""

    name: str
    label: str
    choices: tuple[Choice, ...]
    chosen: str = ""


@dataclass(frozen=True)
class SubmissionPage:
    id: int | str
    track: str
    phase: str
    team: str
    created_at: datetime | None
    state: str  # queued | running | done | cancelled
    precision: int
    filename: str = ""
    done: int = 0
    total: int = 0
    unit: str = "items"
    verdict: str | None = None
    verdict_help: str = ""
    message: str = ""
    where: str = ""
    score: float | None = None
    score_hidden: bool = False
    hidden_message: str = ""
    term_labels: tuple[str, ...] = ()
    systems: tuple[SystemLine, ...] = ()
    warnings: tuple[WarningLine, ...] = ()
    log_tail: str | None = None
    provenance: tuple[FactGroup, ...] = ()
    provenance_more: tuple[Fact, ...] = ()
    timing: TimingTable | None = None  # ROBO: own and platform time per step
    plots: tuple[PlotImage, ...] = ()
    picker: Picker | None = None
    private: bool = False
    queue_position: int | None = None
    competition: str = ""  # the title of the competition it was uploaded to
    slug: str = ""  # and its slug, for the links back to its pages
    version: str = ""
    notes: tuple[str, ...] = field(default_factory=tuple)
    actions: Actions = field(default_factory=Actions)

    @property
    def active(self) -> bool:
        return self.state in ACTIVE_STATES

    @property
    def show_kind(self) -> bool:
        return any(s.kind for s in self.systems)

    @property
    def progress_label(self) -> str:
        if self.state == "queued":
            return "queued" + (
                f" (position {self.queue_position})" if self.queue_position is not None else ""
            )
        if self.total <= 0:
            return self.state
        return f"{self.done}/{self.total} {self.unit}"

    @property
    def verdict_class(self) -> str:
        if self.verdict is None:
            return ""
        if self.verdict == "scored":
            return "verdict-scored"
        if self.verdict == "platform_error":
            return "verdict-platform"
        return "verdict-bad"
