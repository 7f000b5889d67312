"""The participant pages as data: my submissions, quota per phase, the upload forms, the
downloads, and the problem shown when an upload is refused (the API's own problem, verbatim)."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

__all__ = ["Download", "MePage", "MySubmission", "PhaseSlot", "Problem"]


@dataclass(frozen=True)
class MySubmission:
    """One of the team's submissions. ``counted``: the one its board row counts (then ``rank`` of
    ``ranked`` teams, where scores show); ``done``/``total``: live progress while it runs."""

    id: int
    track: str
    phase: str
    filename: str
    created_at: datetime | None
    state: str
    verdict: str | None
    score: float | None
    score_hidden: bool
    precision: int
    done: int = 0
    total: int = 0
    unit: str = "items"
    counted: bool = False
    rank: int | None = None
    ranked: int | None = None
    can_cancel: bool = False
    competition: str = ""  # the title of the competition it was uploaded to

    @property
    def active(self) -> bool:
        return self.state in ("queued", "running")

    @property
    def progress_label(self) -> str:
        if self.state == "running" and self.total > 0:
            return f"{self.done}/{self.total} {self.unit}"
        return self.state


@dataclass(frozen=True)
class PhaseSlot:
    """Where a team stands in one phase: open or not, uploads used of the quota, the next slot."""

    track: str
    phase: str
    label: str
    is_open: bool
    opens_at: datetime | None
    closes_at: datetime | None
    used: int
    limit: int | None  # None = unlimited
    accept: str  # the file input's accept= (".csv" / ".zip")
    hint: str
    next_slot: str  # human text: "now", "when the phase opens …", "none left …"
    phase_id: int = (
        0  # what the upload form sends (``track/phase`` is ambiguous across competitions)
    )
    competition: str = ""  # its competition's title

    @property
    def remaining(self) -> int | None:
        return None if self.limit is None else max(0, self.limit - self.used)

    @property
    def can_upload(self) -> bool:
        return self.is_open and (self.remaining is None or self.remaining > 0)


@dataclass(frozen=True)
class Download:
    """A file of participant data; ``url`` is the API's public download."""

    track: str
    name: str
    label: str
    url: str
    size: int | None = None
    competition: str = ""  # its competition's title


@dataclass(frozen=True)
class Problem:
    """A refused upload: what went wrong in words (``title``), the API's own ``detail`` and
    ``code`` verbatim, where in the file, and ``help`` lines on what would be accepted."""

    title: str
    detail: str
    code: str
    status: int
    where: str = ""
    track: str = ""
    phase: str = ""
    help: tuple[str, ...] = ()


@dataclass(frozen=True)
class MePage:
    name: str
    team: str | None
    now: datetime
    slots: tuple[PhaseSlot, ...]
    submissions: tuple[MySubmission, ...]
    downloads: tuple[Download, ...]
    problem: Problem | None = None
    accepted: int | None = None  # id of a submission just accepted
    warnings: tuple[str, ...] = ()
    chosen: str = ""  # the upload form's pre-selected phase id
    several: bool = False  # more than one competition is hosted: labels name the competition

    @property
    def open_slots(self) -> tuple[PhaseSlot, ...]:
        return tuple(s for s in self.slots if s.can_upload)
