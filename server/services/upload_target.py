"""Who uploads to which phase, read in one statement before an upload's body is read.

An upload needs the uploader (from the token), the phase with its track and competition (rules,
window, bundle) and the team's quota counter. Read separately these were three transactions of
a session each (about nine round trips on PostgreSQL and the ORM's loading of three objects);
here they are one prepared Core statement on a connection that commits per statement
(:meth:`server.db.engine.Database.statements`): one round trip, no ``BEGIN``/``ROLLBACK``. The
phase comes back as transient ORM objects (never attached to a session), so the rules code
(:func:`server.services.phases.check_open`, the serializers) reads it as it reads a loaded one.

Nothing is cached: every upload reads the current token, phase and counter, so a revoked
token, a closed phase or a changed quota takes effect at the next upload as before.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy import bindparam, select

from server.db.engine import Database
from server.db.models import ApiToken, Competition, Phase, QuotaCounter, Team, Track, User
from server.services.accounts import Identity
from server.services.quota import QuotaState
from server.services.tokens import hash_token

_PHASE_COLUMNS = tuple(Phase.__table__.c)
_TRACK_COLUMNS = tuple(Track.__table__.c)
_COMPETITION_COLUMNS = tuple(Competition.__table__.c)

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


@dataclass(frozen=True)
class UploadTarget:
    """The uploader, and the phase (None: no such phase) with the team's quota counter."""

    identity: Identity
    phase: Phase | None
    quota: QuotaState | None


def _keys(model: Any, columns: tuple[Any, ...]) -> tuple[str, ...]:
    mapper = model.__mapper__
    return tuple(mapper.get_property_by_column(c).key for c in columns)


_PHASE_KEYS = _keys(Phase, _PHASE_COLUMNS)
_TRACK_KEYS = _keys(Track, _TRACK_COLUMNS)
_COMPETITION_KEYS = _keys(Competition, _COMPETITION_COLUMNS)


def _build(model: Any, keys: tuple[str, ...], values: tuple[Any, ...]) -> Any:
    return model(**dict(zip(keys, values, strict=True)))


def read(db: Database, token: str, phase_id: int) -> UploadTarget | None:
    """The upload's target, or None when the token is unknown, revoked or its user inactive."""
    with db.statements() as conn:
        row = conn.execute(_TARGET, {"token_hash": hash_token(token), "phase_id": phase_id}).first()
    if row is None:
        return None
    identity = Identity(user_id=row[0], name=row[1], role=row[2], team_id=row[3], team=row[4])
    if row[_P0] is None:
        return UploadTarget(identity=identity, phase=None, quota=None)
    phase = _build(Phase, _PHASE_KEYS, row[_P0:_T0])
    track = _build(Track, _TRACK_KEYS, row[_T0:_C0])
    track.competition = _build(Competition, _COMPETITION_KEYS, row[_C0:])
    phase.track = track
    used, granted = (row[5], row[6]) if row[5] is not None else (0, 0)
    return UploadTarget(
        identity=identity,
        phase=phase,
        quota=QuotaState(quota=phase.quota, used=used, granted=granted),
    )
