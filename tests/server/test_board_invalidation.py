"""The board invalidation rule (server.boards.invalidation): a transaction that changes what a
phase's boards show advances the phase's generation once, at commit, whether the change was made
through the ORM (found by the session events) or said with ``changed`` (Core writes); a change
no board shows, a claim, or a rolled-back transaction leaves it alone. The end-to-end check that
every write path's change shows at once is tests/server/test_board_cache.py."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from server.boards import generation, invalidation
from server.db.engine import Database
from server.db.models import Counting, Phase, ResultSet


def current(db: Database, phase_id: int) -> int:
    with db.read() as session:
        return generation.read(session, phase_id)


def test_an_orm_change_a_board_shows_bumps_once_at_commit(
    db: Database, competition: dict[tuple[str, str], int]
) -> None:
    phase_id = competition[("chem", "validation")]
    start = current(db, phase_id)
    with db.write() as session:
        phase = session.get(Phase, phase_id)
        assert phase is not None
        phase.counting_rule = (
            Counting.LAST if phase.counting_rule != Counting.LAST else Counting.BEST
        )
        session.flush()
        official = session.scalars(
            select(ResultSet).where(ResultSet.phase_id == phase_id, ResultSet.official)
        ).one()
        official.published = not official.published
        assert generation.read(session, phase_id) == start  # not yet: once, at commit
    assert current(db, phase_id) == start + 1


def test_a_change_no_board_shows_and_a_rollback_leave_the_generation(
    db: Database, competition: dict[tuple[str, str], int]
) -> None:
    phase_id = competition[("chem", "validation")]
    start = current(db, phase_id)
    with db.write() as session:
        official = session.scalars(
            select(ResultSet).where(ResultSet.phase_id == phase_id, ResultSet.official)
        ).one()
        official.note = "a note no board shows"
    assert current(db, phase_id) == start

    def change_then_fail() -> None:
        with db.write() as session:
            phase = session.get(Phase, phase_id)
            assert phase is not None
            phase.counting_rule = Counting.SELECTED
            invalidation.changed(session, phase_id)
            session.flush()
            raise RuntimeError("rolled back")

    with pytest.raises(RuntimeError, match="rolled back"):
        change_then_fail()
    assert current(db, phase_id) == start


def test_a_core_write_says_so_and_bumps_each_phase_once(
    db: Database, competition: dict[tuple[str, str], int]
) -> None:
    one, other = competition[("chem", "validation")], competition[("chem", "final")]
    starts = current(db, one), current(db, other)
    with db.write() as session:
        for phase_id in (other, one, other):
            invalidation.changed(session, phase_id)
    assert (current(db, one), current(db, other)) == (starts[0] + 1, starts[1] + 1)
