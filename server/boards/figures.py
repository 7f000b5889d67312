"""What a leaderboard row shows of one finished evaluation, read once per process and kept.

A finished evaluation's results are written once, in the transaction that makes it ``done``
(:mod:`server.queue.recording`; a rerun's copy is a new evaluation, written with its results in
one transaction), and never change afterwards: its per-system scores, the per-kind means in its
``summary``, and (never updated either) its submission's time. So a board computed after a
change needs to read them only for the evaluations it has not seen before, usually the one just
recorded, instead of the per-system rows of every team.

They are kept per database (keyed by the engine's connection pool: another or a disposed engine
starts empty) and per result set, holding the evaluations that counted on that result set's last
computed board, with the board row last built from them (reused while equal). Each is checked against its submission id and stored submission time
before use, and read again if they differ, so not even an id reused after rows were deleted
could show another evaluation's figures.
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict, defaultdict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import bindparam, select
from sqlalchemy.engine import Connection, Dialect

from server.db.models import Evaluation, Submission, SystemResult

CHUNK = 2000
"""Evaluations read per statement when many are new (bounded bind parameters per statement)."""

BATCH = 256
"""Rows fetched at a time (read rows are dropped young: see :data:`server.boards.computation.BATCH`)."""

RESULT_SETS = 8
"""Result sets whose counting evaluations are kept per database, least recently used dropped
(about 1.6 kB per team and result set: 16 MB for 10,000 teams and 6 systems)."""


@dataclass(slots=True)
class Columns:
    """One finished evaluation's figures for the board (never changed once read), and the board
    row last built from them, which the next board reuses if its rank, count, team, selection
    and score are still the same (replaced, never mutated, by whichever board built one last)."""

    submission_id: int
    stored_created: Any  # the submission time as the driver returned it (the check)
    submitted_at: datetime
    kinds: dict[str, Any]
    systems: dict[str, float | None]
    columns: dict[str, Any]  # Entry.columns: "kind:<name>" -> mean loss
    row: Any = None  # server.boards.computation.RankedTeam


_SUMMARIES = select(Evaluation.id, Evaluation.summary).where(
    Evaluation.id.in_(bindparam("ids", expanding=True))
)
_SYSTEMS = (
    select(SystemResult.evaluation_id, SystemResult.system, SystemResult.score)
    .where(SystemResult.evaluation_id.in_(bindparam("ids", expanding=True)))
    .order_by(SystemResult.evaluation_id, SystemResult.system)
)


def _kinds(summary: object) -> Mapping[str, Any]:
    """``summary["kinds"]`` as the board shows it (``{}`` when absent or not a mapping)."""
    return (summary or {}).get("kinds", {}) if isinstance(summary, dict) else {}


def created_parser(dialect: Dialect) -> Callable[[Any], datetime]:
    """``Submission.created_at``'s own conversion of a stored value, for values read raw."""
    column_type = Submission.__table__.c.created_at.type
    process = column_type.dialect_impl(dialect).result_processor(dialect, None)
    if process is None:
        return lambda value: value
    return process  # type: ignore[return-value]


def read(connection: Connection, wanted: Mapping[int, tuple[int, Any]]) -> dict[int, Columns]:
    """Figures of the evaluations ``wanted`` (id -> (submission id, stored submission time)),
    read from the database."""
    parse = created_parser(connection.dialect)
    ids = sorted(wanted)
    summaries: dict[int, object] = {}
    systems: dict[int, dict[str, float | None]] = defaultdict(dict)
    for first in range(0, len(ids), CHUNK):
        chunk = ids[first : first + CHUNK]
        for summary_rows in connection.execute(_SUMMARIES, {"ids": chunk}).partitions(BATCH):
            summaries.update(summary_rows)
        for system_rows in connection.execute(_SYSTEMS, {"ids": chunk}).partitions(BATCH):
            for eid, system, score in system_rows:
                systems[eid][system] = score
    out = {}
    for eid in ids:
        sid, created = wanted[eid]
        columns = {f"kind:{k}": v for k, v in _kinds(summaries.get(eid)).items()}
        out[eid] = Columns(
            submission_id=sid,
            stored_created=created,
            submitted_at=parse(created),
            kinds={k.removeprefix("kind:"): v for k, v in columns.items() if k.startswith("kind:")},
            systems=systems.get(eid, {}),
            columns=columns,
        )
    return out


class ColumnStore:
    """Figures by (result set, evaluation) for one database; thread-safe."""

    def __init__(self, result_sets: int = RESULT_SETS) -> None:
        self.result_sets = result_sets
        self._by_result_set: OrderedDict[int, dict[int, Columns]] = OrderedDict()
        self._guard = threading.Lock()

    def columns(
        self,
        connection: Connection,
        result_set_id: int,
        entries: Sequence[int],
        positions: Sequence[int],
        evaluation_ids: Sequence[int],
        submission_ids: Sequence[int],
        stored_created: Sequence[Any],
    ) -> list[Columns]:
        """Figures of the evaluations of ``entries`` (indexes into ``positions`` and
        ``evaluation_ids``; a position indexes ``submission_ids`` and ``stored_created``), in
        that order: the kept ones that match, the others read from the database."""
        with self._guard:
            known = self._by_result_set.get(result_set_id, {})
        out: list[Any] = []
        missing: dict[int, tuple[int, Any]] = {}
        for index in entries:
            eid, p = evaluation_ids[index], positions[index]
            found = known.get(eid)
            if (
                found is None
                or found.submission_id != submission_ids[p]
                or found.stored_created != stored_created[p]
            ):
                missing[eid] = (submission_ids[p], stored_created[p])
                found = None
            out.append(found)
        if missing:
            read_now = read(connection, missing)
            for i, index in enumerate(entries):
                if out[i] is None:
                    out[i] = read_now[evaluation_ids[index]]
        return out

    def kept(self, result_set_id: int) -> dict[int, Columns]:
        """What is kept for ``result_set_id`` (a copy of the map)."""
        with self._guard:
            return dict(self._by_result_set.get(result_set_id, {}))

    def keep(self, result_set_id: int, columns: dict[int, Columns]) -> None:
        """``columns`` (the counting evaluations of a board just computed) replace what was kept
        for ``result_set_id``: evaluations that no longer count are dropped."""
        with self._guard:
            self._by_result_set[result_set_id] = columns
            self._by_result_set.move_to_end(result_set_id)
            while len(self._by_result_set) > self.result_sets:
                self._by_result_set.popitem(last=False)

    def forget(self) -> None:
        """Drop everything kept (the next board reads every figure again)."""
        with self._guard:
            self._by_result_set.clear()


_stores: weakref.WeakKeyDictionary[object, ColumnStore] = weakref.WeakKeyDictionary()
_stores_guard = threading.Lock()


def store_for(connection: Connection) -> ColumnStore:
    """The store of the database ``connection`` reaches (one per engine pool)."""
    pool = connection.engine.pool
    with _stores_guard:
        found = _stores.get(pool)
        if found is None:
            found = _stores[pool] = ColumnStore()
        return found
