"""Per-team, per-phase upload quota: reserve on accept, refund on platform failure, grant extra.

A reservation is one statement: an upsert of the team's counter row that inserts ``used = 1`` or
increments ``used`` only where ``used < quota + granted``, returning the new count (no row: the
quota is spent). On PostgreSQL ``ON CONFLICT DO UPDATE`` locks the existing row and evaluates the
condition against its latest committed version, so N concurrent uploads against a quota of Q
create exactly min(N, Q) submissions. On SQLite the write transaction (``BEGIN IMMEDIATE``)
serialises them.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, NoReturn

from sqlalchemy import bindparam, select, update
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


#: a team's counter in a phase (built once: every upload reads it)
_COUNTER = select(QuotaCounter.used, QuotaCounter.granted).where(
    QuotaCounter.phase_id == bindparam("phase_id"), QuotaCounter.team_id == bindparam("team_id")
)


def state(session: Session, phase: Phase, team_id: int) -> QuotaState:
    row = session.connection().execute(_COUNTER, {"phase_id": phase.id, "team_id": team_id}).first()
    used, granted = (row[0], row[1]) if row is not None else (0, 0)
    return QuotaState(quota=phase.quota, used=used, granted=granted)


def _exceeded(session: Session, phase_id: int, quota: int | None, team_id: int) -> NoReturn:
    row = session.execute(
        select(QuotaCounter.used, QuotaCounter.granted).where(
            QuotaCounter.phase_id == phase_id, QuotaCounter.team_id == team_id
        )
    ).first()
    current = QuotaState(quota=quota, used=row[0] if row else 0, granted=row[1] if row else 0)
    raise QuotaExceededError(
        f"the team has used all {current.limit} uploads of this phase",
        quota=quota,
        granted=current.granted,
        used=current.used,
    )


@functools.cache
def _charge(dialect: str, *, limited: bool) -> Any:
    """The upsert that charges one upload (prepared once per dialect)."""
    insert = postgresql.insert if dialect == "postgresql" else sqlite.insert
    statement = insert(QuotaCounter).values(
        phase_id=bindparam("phase_id"), team_id=bindparam("team_id"), used=1, granted=0
    )
    return statement.on_conflict_do_update(
        index_elements=[QuotaCounter.phase_id, QuotaCounter.team_id],
        set_={"used": QuotaCounter.used + 1},
        where=(QuotaCounter.used < bindparam("quota") + QuotaCounter.granted) if limited else None,
    ).returning(QuotaCounter.used, QuotaCounter.granted)


def reserve(session: Session, phase_id: int, quota: int | None, team_id: int) -> QuotaState:
    """Charge one upload to the team, or raise :class:`QuotaExceededError` (nothing charged).

    ``quota`` is the phase's current quota (None: unlimited), read in the same transaction.
    """
    if quota is not None and quota <= 0:
        # a first upload would insert used = 1 > quota: only a grant can allow it
        _ensure_counter(session, phase_id, team_id)
        row = session.execute(
            update(QuotaCounter)
            .where(
                QuotaCounter.phase_id == phase_id,
                QuotaCounter.team_id == team_id,
                QuotaCounter.used < quota + QuotaCounter.granted,
            )
            .values(used=QuotaCounter.used + 1)
            .returning(QuotaCounter.used, QuotaCounter.granted)
        ).first()
    else:
        statement = _charge(session.get_bind().dialect.name, limited=quota is not None)
        params = {"phase_id": phase_id, "team_id": team_id, "quota": quota or 0}
        row = session.connection().execute(statement, params).first()
    if row is None:
        _exceeded(session, phase_id, quota, team_id)
    return QuotaState(quota=quota, used=row[0], granted=row[1])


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
