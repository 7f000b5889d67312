"""Uploads and their evaluations: submissions, result sets, evaluations (with leases)."""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum
from typing import Any

from sqlalchemy import Double, Enum, ForeignKey, Index, String, Text, UniqueConstraint, text
from sqlalchemy.orm import Mapped, mapped_column, relationship

from server.db.base import Base, utcnow
from server.db.models.accounts import Team, User
from server.db.models.competition import Phase


class EvaluationState(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    DONE = "done"
    CANCELLED = "cancelled"


ACTIVE_STATES = (EvaluationState.QUEUED, EvaluationState.RUNNING)


class Submission(Base):
    """One upload: content-addressed by sha256 (the bytes live in the blob store)."""

    __tablename__ = "submissions"
    __table_args__ = (Index("ix_submissions_phase_team", "phase_id", "team_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    phase_id: Mapped[int] = mapped_column(ForeignKey("phases.id"))
    team_id: Mapped[int] = mapped_column(ForeignKey("teams.id"))
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id"))
    filename: Mapped[str] = mapped_column(String(255))
    sha256: Mapped[str] = mapped_column(String(64), index=True)
    size: Mapped[int]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    charged: Mapped[bool] = mapped_column(default=True)  # counts against the quota
    selected: Mapped[bool] = mapped_column(default=False)
    cancelled_at: Mapped[datetime | None]
    disqualified_at: Mapped[datetime | None]
    disqualified_reason: Mapped[str | None] = mapped_column(Text)
    upload_info: Mapped[dict[str, Any]] = mapped_column(default=dict)

    phase: Mapped[Phase] = relationship()
    team: Mapped[Team] = relationship()
    user: Mapped[User] = relationship()
    evaluations: Mapped[list[Evaluation]] = relationship(
        back_populates="submission", order_by="Evaluation.id"
    )


class ResultSet(Base):
    """A set of evaluations of a phase. Exactly one per phase is official (feeds the leaderboard);
    ``published`` makes an on-publish phase's official scores visible to participants. A rerun
    creates a new result set and never touches another one."""

    __tablename__ = "result_sets"
    __table_args__ = (
        Index(
            "uq_result_sets_official_phase",
            "phase_id",
            unique=True,
            sqlite_where=text("official"),
            postgresql_where=text("official"),
        ),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    phase_id: Mapped[int] = mapped_column(ForeignKey("phases.id"), index=True)
    name: Mapped[str] = mapped_column(String(100))
    official: Mapped[bool] = mapped_column(default=False)
    published: Mapped[bool] = mapped_column(default=False)
    published_at: Mapped[datetime | None]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    created_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"))
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("result_sets.id"))
    note: Mapped[str] = mapped_column(Text, default="")

    phase: Mapped[Phase] = relationship()


class Evaluation(Base):
    """One evaluation of a submission in a result set, by one evaluator version.

    State machine: queued -> running (claimed with a lease: owner, token, expiry; renewed by
    heartbeat) -> done (verdict + results, written once) | cancelled; a lapsed lease goes back to
    queued until ``attempts`` reaches the limit. ``deadline_at`` bounds the current state.
    """

    __tablename__ = "evaluations"
    __table_args__ = (
        UniqueConstraint("submission_id", "phase_id", "evaluator_version", "result_set_id"),
        Index("ix_evaluations_queue", "state", "priority", "queued_at"),
        # a result set's unfinished evaluations: is a rerun in progress (every upload asks),
        # how much of a set is pending
        Index("ix_evaluations_result_set_state", "result_set_id", "state"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    submission_id: Mapped[int] = mapped_column(ForeignKey("submissions.id"))
    phase_id: Mapped[int] = mapped_column(ForeignKey("phases.id"))
    result_set_id: Mapped[int] = mapped_column(ForeignKey("result_sets.id"), index=True)
    evaluator_version: Mapped[str] = mapped_column(String(100))
    track: Mapped[str] = mapped_column(String(32))
    state: Mapped[EvaluationState] = mapped_column(
        Enum(
            EvaluationState,
            native_enum=False,
            length=20,
            values_callable=lambda e: [m.value for m in e],
        ),
        default=EvaluationState.QUEUED,
    )
    priority: Mapped[int] = mapped_column(default=0)  # lower runs first; reruns use 10
    rerun: Mapped[bool] = mapped_column(default=False)  # reruns never charge or refund quota
    attempts: Mapped[int] = mapped_column(default=0)
    dispatches: Mapped[int] = mapped_column(default=0)
    lease_owner: Mapped[str | None] = mapped_column(String(200))
    lease_token: Mapped[str | None] = mapped_column(String(64))
    lease_expires_at: Mapped[datetime | None]
    deadline_at: Mapped[datetime | None]
    queued_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None]
    heartbeat_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]
    progress_done: Mapped[int] = mapped_column(default=0)
    progress_total: Mapped[int] = mapped_column(default=0)
    verdict: Mapped[str | None] = mapped_column(String(32))
    message: Mapped[str | None] = mapped_column(Text)
    location: Mapped[dict[str, Any]] = mapped_column(default=dict)
    score: Mapped[float | None] = mapped_column(Double)
    summary: Mapped[dict[str, Any]] = mapped_column(default=dict)
    warnings: Mapped[list[Any]] = mapped_column(default=list)
    log_tail: Mapped[str | None] = mapped_column(Text)
    provenance: Mapped[dict[str, Any]] = mapped_column(default=dict)

    submission: Mapped[Submission] = relationship(back_populates="evaluations")
    result_set: Mapped[ResultSet] = relationship()
