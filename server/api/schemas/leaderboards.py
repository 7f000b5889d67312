"""Leaderboards, result sets and their diffs."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, Field

from server.api.params import NO_NUL, DbId


class LeaderboardRow(BaseModel):
    rank: int
    team: str
    score: float | None = Field(description="full precision; null when the team has no score")
    submission_id: int
    submitted_at: datetime
    submission_count: int
    kinds: dict[str, float | None] = Field(description="per robot kind (ROBO), else empty")
    systems: dict[str, float | None]


class Leaderboard(BaseModel):
    competition: str
    track: str
    phase: str
    phase_id: int
    result_set_id: int
    counting_rule: str
    hidden: bool = Field(description="scores are not visible to this viewer: no rows")
    active: int | None = Field(
        description="queued and running evaluations in this result set; null when its scores "
        "are hidden from this viewer (a hidden phase's activity is not public either)"
    )
    rows: list[LeaderboardRow]


class ResultSetOut(BaseModel):
    id: int
    phase_id: int
    name: str
    official: bool
    published: bool
    published_at: datetime | None
    created_at: datetime
    parent_id: int | None
    note: str
    counts: dict[str, int] = Field(description="evaluations by state")
    progress: float = Field(description="fraction of evaluations done or cancelled")


class RerunIn(BaseModel):
    submissions: list[DbId] | None = Field(
        default=None,
        description="submission ids; default: every non-cancelled submission of the phase",
    )
    name: str | None = Field(default=None, max_length=100, pattern=NO_NUL)
    note: str = Field(default="", max_length=2000, pattern=NO_NUL)


class RankChange(BaseModel):
    team: str
    rank_before: int | None
    rank_after: int | None
    score_before: float | None
    score_after: float | None


class SubmissionChange(BaseModel):
    submission_id: int
    team: str
    verdict_before: str | None
    verdict_after: str | None
    score_before: float | None
    score_after: float | None


class ResultSetDiff(BaseModel):
    before: int
    after: int
    ranks: list[RankChange] = Field(description="teams whose rank or score changed")
    submissions: list[SubmissionChange] = Field(
        description="submissions whose verdict or score differ, or that are in only one set"
    )
    pending: int = Field(description="evaluations of either set not finished yet")
    joined: list[int] = Field(
        default_factory=list,
        description="submissions uploaded after the `after` set was created and evaluated into "
        "it too (uploads that arrived while the rerun ran, or added when promoting it)",
    )
    missing: list[int] = Field(
        default_factory=list,
        description="active submissions of the phase with no evaluation in the `after` set; "
        "promoting it queues them into it first (409 result_set_incomplete)",
    )

    @property
    def empty(self) -> bool:
        return not self.ranks and not self.submissions
