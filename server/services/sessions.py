"""Browser sessions: opened with an API token, kept as server-side records, never API tokens.

Signing in checks a real API token and creates a :class:`~server.db.models.WebSession` whose
random value (prefix ``lbds_``) goes into the cookie; only its sha256 is stored. A session is
valid while it has not ended, the token that opened it is unrevoked, its user is active, and it
is within both limits of the settings: ``session_idle_seconds`` since it was last used and
``session_absolute_seconds`` since sign-in. The API's token lookup never reads this table, so a
cookie is no ``Authorization: Bearer`` token, and the sign-in form only takes API tokens, so a
cookie cannot open another session.

Revoking a token ends the sessions it opened; deactivating a user ends all of theirs (both in
:mod:`server.services.accounts`). The ``ended_at`` records say when and why; validity is judged
from the token and the user as well, so no path can leave a session alive behind them. Sessions
that are no longer valid, for whatever reason, are deleted by :func:`prune`, which the janitor
runs every :data:`PRUNE_EVERY_S` (the audit log keeps who signed in when).
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from datetime import datetime, timedelta
from enum import StrEnum

from sqlalchemy import delete, or_, select, update
from sqlalchemy.orm import Session

from server.db.engine import rowcount
from server.db.models import ApiToken, Team, User, WebSession
from server.services import audit
from server.services.audit import Actor
from server.services.principal import Principal
from server.services.tokens import hash_token
from server.settings import Settings

SESSION_PREFIX = "lbds_"
#: a session's ``last_seen_at`` is written at most this often (a page view is otherwise a read)
RENEW_EVERY_S = 60.0
#: the janitor deletes sessions that are no longer valid this often
PRUNE_EVERY_S = 600.0


class Ended(StrEnum):
    SIGNED_OUT = "signed_out"
    TOKEN_REVOKED = "token_revoked"
    USER_DEACTIVATED = "user_deactivated"


class Refused(StrEnum):
    """Why a sign-in opened no session."""

    UNKNOWN = "unknown"  # not an API token, or a revoked one
    DEACTIVATED = "deactivated"  # a token of a user the organizers deactivated


@dataclass(frozen=True)
class Opened:
    cookie: str
    session_id: int


@dataclass(frozen=True)
class Current:
    """A valid session: whose it is, and whether its last use should be written now."""

    session_id: int
    principal: Principal
    renew: bool


def new_cookie() -> str:
    return SESSION_PREFIX + secrets.token_urlsafe(32)


def open_session(session: Session, api_token: str, now: datetime) -> Opened | Refused:
    """A new session for the owner of ``api_token`` (an unrevoked token of an active user)."""
    row = session.execute(
        select(ApiToken.id, ApiToken.revoked_at, User.id, User.name, User.active)
        .join(User, ApiToken.user_id == User.id)
        .where(ApiToken.token_hash == hash_token(api_token))
    ).first()
    if row is None:
        return Refused.UNKNOWN
    token_id, revoked_at, user_id, name, active = row
    if not active:
        return Refused.DEACTIVATED
    if revoked_at is not None:
        return Refused.UNKNOWN
    cookie = new_cookie()
    record = WebSession(
        token_hash=hash_token(cookie),
        user_id=user_id,
        api_token_id=token_id,
        created_at=now,
        last_seen_at=now,
    )
    session.add(record)
    session.flush()
    audit.record(
        session,
        Actor(label=f"user:{user_id}:{name}", user_id=user_id),
        "session.opened",
        f"user:{user_id}",
        session_id=record.id,
        token_id=token_id,
    )
    return Opened(cookie=cookie, session_id=record.id)


def lookup(session: Session, settings: Settings, cookie: str, now: datetime) -> Current | None:
    """The valid session whose cookie is ``cookie``, with its user, in one query; else None."""
    if not cookie.startswith(SESSION_PREFIX):
        return None
    row = session.execute(
        select(
            WebSession.id,
            WebSession.last_seen_at,
            User.id,
            User.name,
            User.role,
            User.team_id,
            Team.name,
        )
        .join(ApiToken, WebSession.api_token_id == ApiToken.id)
        .join(User, WebSession.user_id == User.id)
        .outerjoin(Team, User.team_id == Team.id)
        .where(
            WebSession.token_hash == hash_token(cookie),
            WebSession.ended_at.is_(None),
            WebSession.created_at > now - timedelta(seconds=settings.session_absolute_seconds),
            WebSession.last_seen_at > now - timedelta(seconds=settings.session_idle_seconds),
            ApiToken.revoked_at.is_(None),
            User.active.is_(True),
        )
    ).first()
    if row is None:
        return None
    session_id, last_seen, uid, name, role, team_id, team = row
    renew_every = min(RENEW_EVERY_S, settings.session_idle_seconds / 10)
    return Current(
        session_id=session_id,
        principal=Principal(user_id=uid, name=name, role=role, team_id=team_id, team=team),
        renew=(now - last_seen).total_seconds() >= renew_every,
    )


def touch(session: Session, session_id: int, now: datetime) -> None:
    """Record a use of the session (what the idle limit counts from)."""
    session.execute(
        update(WebSession)
        .where(WebSession.id == session_id, WebSession.ended_at.is_(None))
        .values(last_seen_at=now)
    )


def sign_out(session: Session, cookie: str, now: datetime) -> bool:
    """End the session of ``cookie``; False if there was none open."""
    result = session.execute(
        update(WebSession)
        .where(WebSession.token_hash == hash_token(cookie), WebSession.ended_at.is_(None))
        .values(ended_at=now, ended_why=Ended.SIGNED_OUT.value)
    )
    return rowcount(result) > 0


def end_for_token(session: Session, token_id: int, now: datetime) -> int:
    """End every open session opened with the token ``token_id``; returns how many."""
    result = session.execute(
        update(WebSession)
        .where(WebSession.api_token_id == token_id, WebSession.ended_at.is_(None))
        .values(ended_at=now, ended_why=Ended.TOKEN_REVOKED.value)
    )
    return rowcount(result)


def end_for_user(session: Session, user_id: int, now: datetime) -> int:
    """End every open session of the user; returns how many."""
    result = session.execute(
        update(WebSession)
        .where(WebSession.user_id == user_id, WebSession.ended_at.is_(None))
        .values(ended_at=now, ended_why=Ended.USER_DEACTIVATED.value)
    )
    return rowcount(result)


def prune(session: Session, settings: Settings, now: datetime) -> int:
    """Delete every session that can no longer be used: ended, past either limit, opened with a
    revoked token or belonging to a deactivated user (what :func:`lookup` refuses); returns how
    many. Raising a limit later does not bring pruned sessions back: their owners sign in again.
    """
    result = session.execute(
        delete(WebSession)
        .where(
            or_(
                WebSession.ended_at.is_not(None),
                WebSession.created_at <= now - timedelta(seconds=settings.session_absolute_seconds),
                WebSession.last_seen_at <= now - timedelta(seconds=settings.session_idle_seconds),
                WebSession.api_token_id.in_(
                    select(ApiToken.id).where(ApiToken.revoked_at.is_not(None))
                ),
                WebSession.user_id.in_(select(User.id).where(User.active.is_(False))),
            )
        )
        .execution_options(synchronize_session=False)
    )
    return rowcount(result)
