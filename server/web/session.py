"""Browser sessions for the pages: sign in with an API token, stay signed in with a cookie.

Signing in checks the token the person pasted and opens a server-side session
(:mod:`server.services.sessions`) whose random value is the cookie, so the participant's API
token never sits in a browser and the cookie is no API token: the API refuses it as ``Bearer``,
the sign-in form refuses it, and it ends when the token that opened it is revoked, when its user
is deactivated, when it is not used for ``session_idle_seconds`` and ``session_absolute_seconds``
after sign-in, whichever comes first. The cookie is ``HttpOnly`` and ``SameSite=Lax`` (``Secure``
behind HTTPS). Every POST form carries a CSRF token derived from the session's value; a POST
without the right one is refused, whatever the cookie says.
"""

from __future__ import annotations

import hashlib
import hmac
from dataclasses import dataclass

from fastapi import Request

from server.context import ServiceContext
from server.db.base import utcnow
from server.services import sessions
from server.services.principal import Principal
from server.services.sessions import Refused

COOKIE = "lbd_session"


@dataclass(frozen=True)
class WebSession:
    """Who is signed in (``None`` principal = anonymous) and the session's CSRF token."""

    principal: Principal | None
    csrf: str

    @property
    def organizer(self) -> bool:
        return self.principal is not None and self.principal.is_organizer


def max_age_s(ctx: ServiceContext) -> int:
    """The cookie's lifetime: the session's absolute limit (the server enforces both limits)."""
    return int(ctx.settings.session_absolute_seconds)


def csrf_token(session_token: str) -> str:
    """The form token of a session: not guessable without the cookie, stable for the session."""
    return hashlib.sha256(b"lbd-csrf\0" + session_token.encode("utf-8")).hexdigest()


def csrf_ok(session_token: str | None, submitted: str | None) -> bool:
    if not session_token or not submitted:
        return False
    return hmac.compare_digest(csrf_token(session_token), submitted)


def current(ctx: ServiceContext, request: Request) -> WebSession:
    """The session of ``request`` (anonymous when the cookie is missing, unknown or ended)."""
    cookie = request.cookies.get(COOKIE)
    if not cookie:
        return WebSession(None, "")
    now = utcnow()
    with ctx.db.read() as session:
        found = sessions.lookup(session, ctx.settings, cookie, now)
    if found is None:
        return WebSession(None, "")
    if found.renew:
        with ctx.db.write() as session:
            sessions.touch(session, found.session_id, now)
    return WebSession(found.principal, csrf_token(cookie))


def sign_in(ctx: ServiceContext, api_token: str) -> str | Refused:
    """The cookie of a new session for the owner of ``api_token``, or why there is none."""
    with ctx.db.write() as session:
        opened = sessions.open_session(session, api_token.strip(), utcnow())
    return opened if isinstance(opened, Refused) else opened.cookie


def sign_out(ctx: ServiceContext, session_token: str) -> None:
    """End the session (the user's tokens and other sessions stay valid)."""
    with ctx.db.write() as session:
        sessions.sign_out(session, session_token, utcnow())
