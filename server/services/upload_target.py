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

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import bindparam, select
from sqlalchemy.engine import Dialect

from server.db.engine import Database
from server.db.loop_connections import LoopConnections, LoopStatement
from server.db.models import ApiToken, Competition, Phase, QuotaCounter, Team, Track, User
from server.services.principal import Principal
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

    identity: Principal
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
    identity = Principal(user_id=row[0], name=row[1], role=row[2], team_id=row[3], team=row[4])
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
    """:func:`read` awaited on the event loop's own connections (PostgreSQL,
    :mod:`server.db.loop_connections`): no hop to the thread pool, no SQLAlchemy execution; the
    same statement and the columns' result processors, so the same target as :func:`read`."""

    def __init__(self, connections: LoopConnections, dialect: Dialect) -> None:
        self.connections = connections
        self.statement = LoopStatement(_TARGET, dialect)

    async def read(self, token: str, phase_id: int) -> UploadTarget | None:
        params = {"token_hash": hash_token(token), "phase_id": phase_id}
        return _target(await self.connections.first(self.statement, params))
