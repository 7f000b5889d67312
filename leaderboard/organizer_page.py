"""The organizer pages as data: the queue and workers, recent failures, and a phase's result sets
with the diff between two of them."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

__all__ = [
    "DiffLine",
    "FailureCount",
    "FailureLine",
    "PhaseLink",
    "ResultSetLine",
    "ResultSetsPage",
    "RunningLine",
    "StatusPage",
    "WaitingLine",
    "WorkerLine",
]


@dataclass(frozen=True)
class RunningLine:
    evaluation_id: int
    submission_id: int
    team: str
    track: str
    phase: str
    worker: str
    started_at: datetime | None
    lease_expires_at: datetime | None
    done: int
    total: int
    attempts: int
    competition: str = ""  # its competition's title (shown when the server hosts several)


@dataclass(frozen=True)
class WaitingLine:
    evaluation_id: int
    submission_id: int
    team: str
    track: str
    phase: str
    queued_at: datetime | None
    attempts: int
    competition: str = ""  # its competition's title (shown when the server hosts several)


@dataclass(frozen=True)
class WorkerLine:
    name: str
    host: str
    heartbeat_at: datetime | None
    current_evaluation_id: int | None
    evaluations_done: int
    alive: bool


@dataclass(frozen=True)
class FailureCount:
    verdict: str
    count: int
    latest_at: datetime | None


@dataclass(frozen=True)
class FailureLine:
    evaluation_id: int
    submission_id: int
    team: str
    track: str
    phase: str
    verdict: str
    message: str
    finished_at: datetime | None
    competition: str = ""  # its competition's title (shown when the server hosts several)


@dataclass(frozen=True)
class PhaseLink:
    track: str
    phase: str
    label: str
    visibility: str  # the code: "public" | "on_publish"
    published: bool
    visibility_text: str = ""  # the same in words
    slug: str = ""  # its competition's
    competition: str = ""  # its competition's title


@dataclass(frozen=True)
class StatusPage:
    now: datetime
    queued: int
    running_count: int
    oldest_queued_at: datetime | None
    running: tuple[RunningLine, ...]
    waiting: tuple[WaitingLine, ...]
    workers: tuple[WorkerLine, ...]
    failure_counts: tuple[FailureCount, ...]
    failures: tuple[FailureLine, ...]
    phases: tuple[PhaseLink, ...]
    version: str = ""
    competition: str = ""  # the competition this page is about (its title); "" for the server's
    slug: str = ""
    several: bool = False  # the server's page of several competitions: lines name theirs

    @property
    def by_competition(self) -> list[tuple[str, str, list[PhaseLink]]]:
        """(slug, title, phase links) of each competition, in the order of ``phases``."""
        out: list[tuple[str, str, list[PhaseLink]]] = []
        for link in self.phases:
            if not out or out[-1][0] != link.slug:
                out.append((link.slug, link.competition, []))
            out[-1][2].append(link)
        return out

    @property
    def active(self) -> int:
        return self.queued + self.running_count


@dataclass(frozen=True)
class ResultSetLine:
    id: int
    name: str
    created_at: datetime | None
    official: bool
    published: bool
    evaluations: int
    finished: int
    note: str = ""


@dataclass(frozen=True)
class DiffLine:
    """A team whose rank or score differs between two result sets (``None`` = absent there)."""

    team: str
    old_rank: int | None
    new_rank: int | None
    old_score: float | None
    new_score: float | None

    @property
    def rank_change(self) -> int | None:
        if self.old_rank is None or self.new_rank is None:
            return None
        return self.old_rank - self.new_rank  # positive = moved up


@dataclass(frozen=True)
class ResultSetsPage:
    track: str
    phase: str
    title: str
    visibility: str
    published: bool
    precision: int
    sets: tuple[ResultSetLine, ...]
    visibility_text: str = ""
    diff_from: int | None = None
    diff_to: int | None = None
    diff: tuple[DiffLine, ...] | None = None
    diff_error: str = ""
    slug: str = ""  # the phase's competition
    competition: str = ""  # its title
