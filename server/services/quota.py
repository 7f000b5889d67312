"""Per-team, per-phase upload quota: reserve on accept, refund on platform failure, grant extra.

A reservation is one conditional UPDATE (``used < quota + granted``). On PostgreSQL the UPDATE
takes the counter row's lock, and a concurrent UPDATE waits and then re-checks the condition
against the committed row (READ COMMITTED re-evaluation), so N concurrent uploads against a quota
of Q create exactly min(N, Q) submissions. On SQLite the write transaction (``BEGIN IMMEDIATE``)
serialises them.
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from server.db.models import Phase, QuotaCounter
from server.services.errors import QuotaExceededError


@dataclass(frozen=True)
class QuotaState:
    quota: int | None  # None = unlimited
    used: int
    granted: int

    @property
    def limit(self) -> int | None:
        return None if self.quota is None else self.quota + self.granted

    @property
    def remaining(self) -> int | None:
        limit = self.limit
        return None if limit is None else max(limit - self.used, 0)


def _ensure_counter(session: Session, phase_id: int, team_id: int) -> None:
    values = {"phase_id": phase_id, "team_id": team_id, "used": 0, "granted": 0}
    if session.get_bind().dialect.name == "postgresql":
        session.execute(postgresql.insert(QuotaCounter).values(**values).on_conflict_do_nothing())
    else:
        session.execute(sqlite.insert(QuotaCounter).values(**values).on_conflict_do_nothing())


def state(session: Session, phase: Phase, team_id: int) -> QuotaState:
    row = session.execute(
        select(QuotaCounter.used, QuotaCounter.granted).where(
            QuotaCounter.phase_id == phase.id, QuotaCounter.team_id == team_id
        )
    ).first()
    used, granted = (row[0], row[1]) if row is not None else (0, 0)
    return QuotaState(quota=phase.quota, used=used, granted=granted)


def reserve(session: Session, phase: Phase, team_id: int) -> QuotaState:
    """Charge one upload to the team, or raise :class:`QuotaExceededError` (nothing charged)."""
    _ensure_counter(session, phase.id, team_id)
    where = [QuotaCounter.phase_id == phase.id, QuotaCounter.team_id == team_id]
    if phase.quota is not None:
        where.append(QuotaCounter.used < phase.quota + QuotaCounter.granted)
    row = session.execute(
        update(QuotaCounter)
        .where(*where)
        .values(used=QuotaCounter.used + 1)
        .returning(QuotaCounter.used, QuotaCounter.granted)
    ).first()
    if row is None:
        current = state(session, phase, team_id)
        raise QuotaExceededError(
            f"the team has used all {current.limit} uploads of this phase",
            quota=phase.quota,
            granted=current.granted,
            used=current.used,
        )
    used, granted = row[0], row[1]
    return QuotaState(quota=phase.quota, used=used, granted=granted)


def refund(session: Session, phase_id: int, team_id: int) -> None:
    session.execute(
        update(QuotaCounter)
        .where(
            QuotaCounter.phase_id == phase_id,
            QuotaCounter.team_id == team_id,
            QuotaCounter.used > 0,
        )
        .values(used=QuotaCounter.used - 1)
    )


def grant(session: Session, phase: Phase, team_id: int, extra: int) -> QuotaState:
    _ensure_counter(session, phase.id, team_id)
    session.execute(
        update(QuotaCounter)
        .where(QuotaCounter.phase_id == phase.id, QuotaCounter.team_id == team_id)
        .values(granted=QuotaCounter.granted + extra)
    )
    return state(session, phase, team_id)
