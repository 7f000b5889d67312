"""Browser sessions for the pages: sign in with an API token, stay signed in with a cookie.

Signing in checks the token the person pasted and issues a *separate* token labelled
``web session`` for the cookie, so the participant's own API token never sits in a browser and
signing out revokes only the session. The cookie is ``HttpOnly`` and ``SameSite=Lax`` (``Secure``
behind HTTPS). Every POST form carries a CSRF token derived from the session token; a POST without
the right one is refused, whatever the cookie says.
"""

from __future__ import annotations

import hashlib
import hmac
from dataclasses import dataclass

from fastapi import Request
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.api.deps import Principal
from server.context import ServiceContext
from server.db.models import ApiToken, Team, User
from server.services import accounts
from server.services.audit import Actor
from server.services.tokens import hash_token

COOKIE = "lbd_session"
SESSION_LABEL = "web session"
MAX_AGE_S = 14 * 24 * 3600


@dataclass(frozen=True)
class WebSession:
    """Who is signed in (``None`` principal = anonymous) and the session's CSRF token."""

    principal: Principal | None
    csrf: str

    @property
    def organizer(self) -> bool:
        return self.principal is not None and self.principal.is_organizer


def csrf_token(session_token: str) -> str:
    """The form token of a session: not guessable without the cookie, stable for the session."""
    return hashlib.sha256(b"lbd-csrf\0" + session_token.encode("utf-8")).hexdigest()


def csrf_ok(session_token: str | None, submitted: str | None) -> bool:
    if not session_token or not submitted:
        return False
    return hmac.compare_digest(csrf_token(session_token), submitted)


def principal_of(user: User) -> Principal:
    team: Team | None = user.team
    return Principal(
        user_id=user.id,
        name=user.name,
        role=user.role,
        team_id=user.team_id,
        team=team.name if team else None,
    )


def current(ctx: ServiceContext, request: Request) -> WebSession:
    """The session of ``request`` (anonymous when the cookie is missing, unknown or revoked)."""
    token = request.cookies.get(COOKIE)
    if not token:
        return WebSession(None, "")
    with ctx.db.read() as session:
        user = accounts.authenticate(session, token)
        if user is None:
            return WebSession(None, "")
        return WebSession(principal_of(user), csrf_token(token))


def sign_in(ctx: ServiceContext, api_token: str) -> str | None:
    """A new session token for the owner of ``api_token``, or None if that token is not valid."""
    with ctx.db.write() as session:
        user = accounts.authenticate(session, api_token.strip())
        if user is None:
            return None
        actor = Actor(label=f"user:{user.id}:{user.name}", user_id=user.id)
        _, token = accounts.issue_token(session, user, SESSION_LABEL, actor)
        return token


def sign_out(ctx: ServiceContext, session_token: str) -> None:
    """Revoke the session token (other tokens of the user stay valid)."""
    with ctx.db.write() as session:
        row = _token_row(session, session_token)
        if row is None or row.label != SESSION_LABEL:
            return
        actor = Actor(label=f"user:{row.user_id}", user_id=row.user_id)
        accounts.revoke_token(session, row.id, actor)


def _token_row(session: Session, token: str) -> ApiToken | None:
    return session.scalar(select(ApiToken).where(ApiToken.token_hash == hash_token(token)))
