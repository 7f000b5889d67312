"""What is being competed in: competitions, their tracks, the tracks' phases, and team quotas."""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum
from typing import Any

from sqlalchemy import Enum, ForeignKey, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column, relationship

from server.db.base import Base, utcnow


def _values(enum: type[StrEnum]) -> list[str]:
    return [m.value for m in enum]


class Visibility(StrEnum):
    """Who sees a phase's scores: everyone at once, or nobody but organizers until published."""

    PUBLIC = "public"
    ON_PUBLISH = "on_publish"


class Counting(StrEnum):
    BEST = "best"
    LAST = "last"
    SELECTED = "selected"


class Competition(Base):
    __tablename__ = "competitions"

    id: Mapped[int] = mapped_column(primary_key=True)
    slug: Mapped[str] = mapped_column(String(64), unique=True)
    title: Mapped[str] = mapped_column(String(200))
    bundle_path: Mapped[str] = mapped_column(String(1000))
    bundle_checksum: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    tracks: Mapped[list[Track]] = relationship(back_populates="competition", order_by="Track.id")


class Track(Base):
    __tablename__ = "tracks"
    __table_args__ = (UniqueConstraint("competition_id", "name"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    competition_id: Mapped[int] = mapped_column(ForeignKey("competitions.id"))
    name: Mapped[str] = mapped_column(String(32))  # "chem" | "robo"
    title: Mapped[str] = mapped_column(String(200))

    competition: Mapped[Competition] = relationship(back_populates="tracks")
    phases: Mapped[list[Phase]] = relationship(back_populates="track", order_by="Phase.id")


class Phase(Base):
    """A phase of a track: when it is open, who sees scores, how many uploads, which one counts.

    ``budgets`` are the ROBO compute budgets (2021 defaults); ``limits`` the upload limits.
    """

    __tablename__ = "phases"
    __table_args__ = (UniqueConstraint("track_id", "name"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    track_id: Mapped[int] = mapped_column(ForeignKey("tracks.id"))
    name: Mapped[str] = mapped_column(String(32))  # "validation" | "final"
    title: Mapped[str] = mapped_column(String(200))
    opens_at: Mapped[datetime | None]
    closes_at: Mapped[datetime | None]
    visibility: Mapped[Visibility] = mapped_column(
        Enum(Visibility, native_enum=False, length=20, values_callable=_values)
    )
    quota: Mapped[int | None]  # uploads per team in the phase; None = unlimited
    counting_rule: Mapped[Counting] = mapped_column(
        Enum(Counting, native_enum=False, length=20, values_callable=_values)
    )
    budgets: Mapped[dict[str, Any]] = mapped_column(default=dict)
    limits: Mapped[dict[str, Any]] = mapped_column(default=dict)
    #: bumped by every rerun creation and promotion (:func:`server.services.reruns.lock_phase`),
    #: so that an upload's one-statement accept, which reads the row under a lock, sees that one
    #: committed while it waited (its other reads are of the statement's older snapshot)
    rerun_generation: Mapped[int] = mapped_column(default=0, server_default="0")

    track: Mapped[Track] = relationship(back_populates="phases")


class QuotaCounter(Base):
    """Uploads a team has been charged in a phase, and extra uploads granted by organizers.

    The accept path increments ``used`` with a conditional UPDATE (``used < quota + granted``):
    a row lock on PostgreSQL, the database write lock on SQLite, so concurrent uploads cannot
    overrun the quota.
    """

    __tablename__ = "quota_counters"

    phase_id: Mapped[int] = mapped_column(ForeignKey("phases.id"), primary_key=True)
    team_id: Mapped[int] = mapped_column(ForeignKey("teams.id"), primary_key=True)
    used: Mapped[int] = mapped_column(default=0)
    granted: Mapped[int] = mapped_column(default=0)
