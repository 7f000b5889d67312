"""Who uploads to which phase, read in one statement before an upload's body is read.

An upload needs the uploader (from the token), the phase with its track and competition (rules,
window, bundle) and the team's quota counter. Read separately these were three transactions of
a session each (about nine round trips on PostgreSQL and the ORM's loading of three objects);
here they are one prepared Core statement on a connection that commits per statement
(:meth:`server.db.engine.Database.statements`): one round trip, no ``BEGIN``/``ROLLBACK``. The
phase comes back as transient ORM objects (never attached to a session, with only the columns the upload
uses set), so the rules code (:func:`server.services.phases.check_open`, the serializers) reads
it as it reads a loaded one; the objects built for a row are reused while the phase's row, read
again by every upload, has the same values.

So nothing is stale: every upload reads the current token, phase and counter, and a revoked
token, a closed phase or a changed quota takes effect at the next upload as before.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import bindparam, select
from sqlalchemy.engine import Dialect

from server.db.engine import Database
from server.db.models import ApiToken, Competition, Phase, QuotaCounter, Team, Track, User
from server.services.accounts import Identity
from server.services.quota import QuotaState
from server.services.tokens import hash_token

#: what an upload reads of its phase (the rules: window, quota, limits, visibility) and of its
#: track and competition (the bundle); the transient objects have only these set
_PHASE_COLUMNS = (
    Phase.id, Phase.name, Phase.opens_at, Phase.closes_at, Phase.visibility, Phase.quota,
    Phase.limits, Phase.rerun_generation,
)  # fmt: skip
_TRACK_COLUMNS = (Track.id, Track.name)
_COMPETITION_COLUMNS = (
    Competition.id, Competition.slug, Competition.bundle_path, Competition.bundle_checksum,
)  # fmt: skip

#: the token's user (active, unrevoked) and, whether or not the phase exists, its rows
_TARGET = (
    select(
        User.id,
        User.name,
        User.role,
        User.team_id,
        Team.name,
        QuotaCounter.used,
        QuotaCounter.granted,
        *_PHASE_COLUMNS,
        *_TRACK_COLUMNS,
        *_COMPETITION_COLUMNS,
    )
    .select_from(ApiToken)
    .join(User, ApiToken.user_id == User.id)
    .outerjoin(Team, User.team_id == Team.id)
    .outerjoin(Phase, Phase.id == bindparam("phase_id"))
    .outerjoin(Track, Track.id == Phase.track_id)
    .outerjoin(Competition, Competition.id == Track.competition_id)
    .outerjoin(
        QuotaCounter, (QuotaCounter.phase_id == Phase.id) & (QuotaCounter.team_id == User.team_id)
    )
    .where(
        ApiToken.token_hash == bindparam("token_hash"),
        ApiToken.revoked_at.is_(None),
        User.active.is_(True),
    )
)
_P0 = 7
_T0 = _P0 + len(_PHASE_COLUMNS)
_C0 = _T0 + len(_TRACK_COLUMNS)
_PHASE_KEYS = tuple(c.key for c in _PHASE_COLUMNS)
_TRACK_KEYS = tuple(c.key for c in _TRACK_COLUMNS)
_COMPETITION_KEYS = tuple(c.key for c in _COMPETITION_COLUMNS)

#: the transient phase built from a row, by phase id, with the row's values: reused only while
#: the phase's current row (read by every upload) has exactly these values, so never stale
_phases: dict[int, tuple[tuple[Any, ...], Phase]] = {}


@dataclass(frozen=True)
class UploadTarget:
    """The uploader, and the phase (None: no such phase) with the team's quota counter."""

    identity: Identity
    phase: Phase | None
    quota: QuotaState | None


def _phase(values: tuple[Any, ...]) -> Phase:
    """The phase of a row's values: the one built before for the same values, or a new one.

    Only read, never changed or attached to a session (callers treat it as the rules)."""
    phase_id = values[0]
    cached = _phases.get(phase_id)
    if cached is not None and cached[0] == values:
        return cached[1]
    phase = Phase(**dict(zip(_PHASE_KEYS, values[: _T0 - _P0], strict=True)))
    track = Track(**dict(zip(_TRACK_KEYS, values[_T0 - _P0 : _C0 - _P0], strict=True)))
    track.competition = Competition(
        **dict(zip(_COMPETITION_KEYS, values[_C0 - _P0 :], strict=True))
    )
    phase.track = track
    if len(_phases) >= 256:
        _phases.clear()
    _phases[phase_id] = (values, phase)
    return phase


def read(db: Database, token: str, phase_id: int) -> UploadTarget | None:
    """The upload's target, or None when the token is unknown, revoked or its user inactive."""
    with db.statements() as conn:
        row = conn.execute(_TARGET, {"token_hash": hash_token(token), "phase_id": phase_id}).first()
    return _target(row)


def _target(row: Sequence[Any] | None) -> UploadTarget | None:
    if row is None:
        return None
    identity = Identity(user_id=row[0], name=row[1], role=row[2], team_id=row[3], team=row[4])
    if row[_P0] is None:
        return UploadTarget(identity=identity, phase=None, quota=None)
    phase = _phase(tuple(row[_P0:]))
    used, granted = (row[5], row[6]) if row[5] is not None else (0, 0)
    return UploadTarget(
        identity=identity,
        phase=phase,
        quota=QuotaState(quota=phase.quota, used=used, granted=granted),
    )


class AsyncTargetReads:
    """:func:`read` on the event loop (PostgreSQL): the same statement on asyncio psycopg
    connections in autocommit, so that an upload's read before its body costs no hop to the
    thread pool and no SQLAlchemy execution (about a fifth of the API's CPU per upload went to
    the two hops and the two statements' SQLAlchemy layers). The statement is :data:`_TARGET`
    compiled once for the engine's dialect, and the row goes through the columns' own result
    processors (enums, UTC datetimes), so the target is the one :func:`read` returns.

    Up to ``size`` connections (requests beyond wait for one); bound to the event loop it first
    runs on, and reconnecting on another (a new TestClient). A failed read closes its
    connection and raises, as :func:`read` would.
    """

    def __init__(self, url: str, dialect: Dialect, size: int) -> None:
        from server.services.generation_reads import conninfo

        self.conninfo = conninfo(url)
        self.size = max(1, size)
        self.sql = _TARGET.compile(dialect=dialect).string  # psycopg's %(name)s placeholders
        processors: list[Callable[[Any], Any] | None] = [
            column.type.dialect_impl(dialect).result_processor(dialect, None)
            for column in _TARGET.selected_columns
        ]
        self._processors = processors
        self._loop: asyncio.AbstractEventLoop | None = None
        self._idle: list[Any] = []
        self._open = 0
        self._freed: asyncio.Condition | None = None

    def _bind(self) -> asyncio.Condition:
        loop = asyncio.get_running_loop()
        if loop is not self._loop or self._freed is None:
            self.close()
            self._loop = loop
            self._freed = asyncio.Condition()
        return self._freed

    async def _acquire(self) -> Any:
        import psycopg

        freed = self._bind()
        async with freed:
            while not self._idle and self._open >= self.size:
                await freed.wait()
            if self._idle:
                return self._idle.pop()
            self._open += 1
        try:
            return await psycopg.AsyncConnection.connect(self.conninfo, autocommit=True)
        except BaseException:
            await self._release(None)
            raise

    async def _release(self, conn: Any) -> None:
        freed = self._freed
        if freed is None or asyncio.get_running_loop() is not self._loop:
            _finish(conn)  # closed, or rebound to another loop, meanwhile
            return
        async with freed:
            if conn is None:
                self._open -= 1
            else:
                self._idle.append(conn)
            freed.notify()

    async def read(self, token: str, phase_id: int) -> UploadTarget | None:
        """:func:`read`, awaited on the event loop."""
        params = {"token_hash": hash_token(token), "phase_id": phase_id}
        conn = await self._acquire()
        try:
            cursor = await conn.execute(self.sql, params, prepare=True)
            raw = await cursor.fetchone()
        except BaseException:
            _finish(conn)
            await self._release(None)
            raise
        await self._release(conn)
        if raw is None:
            return None
        row = [
            value if process is None else process(value)
            for value, process in zip(raw, self._processors, strict=True)
        ]
        return _target(row)

    def close(self) -> None:
        """Close every idle connection (at the libpq level: no await, any loop)."""
        for conn in self._idle:
            _finish(conn)
        self._idle = []
        self._open = 0
        self._freed = None


def _finish(conn: Any) -> None:
    if conn is not None:
        with contextlib.suppress(Exception):
            conn.pgconn.finish()
