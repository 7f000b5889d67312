"""A phase's board generation: a counter that every change to what the phase's boards show
advances in the transaction that makes the change, so a board cached under the generation read
before computing it can never be stale.

Every transaction that changes anything a phase's board shows bumps the phase's generation
(:func:`bump`) once, just before it commits: the rule of what counts as such a change, and the
session events that apply it, are :mod:`server.boards.invalidation`'s. A request reads the generation first (one primary-key read) and serves
a cached board (:mod:`server.boards.cache`) only when it was computed at that generation or
later; otherwise it computes the board in the same read transaction and caches it under the
generation it read. Because the generation is read before the board, the cached board is never
older than its tag: it reflects at least every change committed before the request started.
"""

from __future__ import annotations

import functools
from typing import Any

from sqlalchemy import bindparam, select
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from server.db.models import BoardGeneration


@functools.cache
def _bump(dialect: str) -> Any:
    insert = postgresql.insert if dialect == "postgresql" else sqlite.insert
    statement = insert(BoardGeneration).values(phase_id=bindparam("phase_id"), generation=1)
    return statement.on_conflict_do_update(
        index_elements=[BoardGeneration.phase_id],
        set_={"generation": BoardGeneration.generation + 1},
    )


_GENERATION = select(BoardGeneration.generation).where(
    BoardGeneration.phase_id == bindparam("phase_id")
)


def bump(session: Session, phase_id: int) -> None:
    """Invalidate every cached board of the phase, as part of the current transaction."""
    statement = _bump(session.get_bind().dialect.name)
    session.connection().execute(statement, {"phase_id": phase_id})


def read(session: Session, phase_id: int) -> int:
    """The phase's generation as this transaction sees it (0 if never bumped)."""
    found = session.connection().execute(_GENERATION, {"phase_id": phase_id}).scalar()
    return int(found or 0)
