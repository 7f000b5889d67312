"""Submissions and their evaluations, as participants and organizers see them."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, Field

from server.api.params import NO_NUL


class Progress(BaseModel):
    done: int
    total: int


class SystemScore(BaseModel):
    system: str
    kind: str | None
    score: float | None
    terms: dict[str, Any]


class EvaluationOut(BaseModel):
    """One evaluation of a submission (organizers see all of them, in every result set)."""

    id: int
    result_set_id: int
    result_set: str
    official: bool
    evaluator_version: str
    rerun: bool
    state: str
    attempts: int
    progress: Progress
    verdict: str | None
    score: float | None
    message: str | None
    queued_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    lease_owner: str | None
    lease_expires_at: datetime | None
    deadline_at: datetime | None


class SubmissionOut(BaseModel):
    """A submission with its official evaluation.

    When ``scores_hidden`` is true (a final phase not yet published) ``score``, ``systems``,
    ``summary``, ``message``, ``location``, ``log_tail`` and ``provenance`` are withheld.
    """

    id: int
    competition: str
    track: str
    phase: str
    phase_id: int
    team: str
    user: str
    filename: str
    sha256: str
    size: int
    created_at: datetime
    selected: bool
    charged: bool
    cancelled: bool
    disqualified: bool
    disqualified_reason: str | None = None
    upload_warnings: list[Any] = Field(default_factory=list)
    state: str
    progress: Progress
    verdict: str | None
    score: float | None
    scores_hidden: bool
    systems: list[SystemScore]
    summary: dict[str, Any]
    warnings: list[Any]
    message: str | None
    location: dict[str, Any]
    log_tail: str | None
    provenance: dict[str, Any] | None
    notices: list[str] = Field(default_factory=list, description="things to know about this upload")
    evaluations: list[EvaluationOut] | None = Field(default=None, description="organizers only")


class SubmissionList(BaseModel):
    items: list[SubmissionOut]
    total: int


class ItemOut(BaseModel):
    item: str
    system: str
    score: float | None
    terms: dict[str, Any]
    has_series: bool


class SeriesOut(BaseModel):
    item: str
    arrays: dict[str, list[Any]]


class ReasonIn(BaseModel):
    reason: str = Field(min_length=1, max_length=2000, pattern=NO_NUL)


class CancelIn(BaseModel):
    refund: bool = Field(default=True, description="give the upload back to the team's quota")
