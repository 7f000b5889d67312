"""The competition's front page as data: each track's task, how it is scored, its phases (when
they are open, what is public when, which submission counts, the quota), the rules a submission
runs under, the data to download, the current leaders of the public boards, and how to submit.

The tasks and the scoring formulas are those of the two Learning-by-Doing track kinds this server
evaluates (CHEM, ROBO); the figures on the page (systems, instances, budgets, limits, dates) come
from the loaded competition.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime

from leaderboard.board import BoardRow
from leaderboard.participant_page import Download

__all__ = [
    "CompetitionList",
    "ListedCompetition",
    "ListedPhase",
    "OverviewPage",
    "PhaseSummary",
    "Rule",
    "TrackOverview",
]


@dataclass(frozen=True)
class Rule:
    """One line of a track's rules: what is limited and to what, in words."""

    label: str
    value: str


@dataclass(frozen=True)
class PhaseSummary:
    track: str
    phase: str
    label: str
    title: str
    opens_at: datetime | None
    closes_at: datetime | None
    is_open: bool
    visibility: str  # "public" | "on_publish"
    published: bool
    counting: str  # in words: "the best scored submission"
    quota: int | None
    scope: str  # what is scored, in words: "300 instances of 6 systems"
    api_id: int  # the phase's id in the API's URLs
    leaders: tuple[BoardRow, ...] = ()  # the first rows of its board, where scores are public
    ranked: int = 0  # teams with a score on that board
    precision: int = 4

    @property
    def scores_public(self) -> bool:
        return self.visibility == "public" or self.published


@dataclass(frozen=True)
class TrackOverview:
    name: str  # "chem" | "robo"
    title: str
    phases: tuple[PhaseSummary, ...]
    rules: tuple[Rule, ...]
    downloads: tuple[Download, ...]
    facts: dict[str, str] = field(default_factory=dict)  # figures the task text quotes


@dataclass(frozen=True)
class OverviewPage:
    competition: str
    now: datetime
    tracks: tuple[TrackOverview, ...]
    site_url: str  # what the command-line examples point at
    signed_in: bool = False
    slug: str = ""  # the competition's, for its URLs and the API's


@dataclass(frozen=True)
class ListedPhase:
    """A phase as the list of competitions shows it (dates and openness, never scores)."""

    label: str
    title: str
    is_open: bool
    opens_at: datetime | None
    closes_at: datetime | None
    scores_public: bool
    track: str = ""
    phase: str = ""


@dataclass(frozen=True)
class ListedCompetition:
    """One line of the server's front page when it hosts several competitions."""

    slug: str
    title: str
    tracks: tuple[str, ...]  # the tracks' titles
    phases: tuple[ListedPhase, ...]
    now: datetime

    @property
    def open_phases(self) -> tuple[ListedPhase, ...]:
        return tuple(p for p in self.phases if p.is_open)

    @property
    def next_deadline(self) -> ListedPhase | None:
        """The open phase that closes first (None: none open closes)."""
        closing = [p for p in self.open_phases if p.closes_at is not None]
        return min(closing, key=lambda p: p.closes_at or self.now, default=None)

    @property
    def next_opening(self) -> ListedPhase | None:
        """The phase that opens next (None: none is still to open)."""
        later = [p for p in self.phases if p.opens_at is not None and p.opens_at > self.now]
        return min(later, key=lambda p: p.opens_at or self.now, default=None)


@dataclass(frozen=True)
class CompetitionList:
    now: datetime
    competitions: tuple[ListedCompetition, ...]
