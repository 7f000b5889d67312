"""Request dependencies: the service context, database sessions, and who is asking.

One place commits per request: :func:`write_session` commits when the route returns (before the
response is sent, ``scope="function"``) and rolls back if it raised. Read-only routes use
:func:`read_session`. Work registered with :func:`server.db.hooks.after_commit` (dispatching an
evaluation) runs only after the commit succeeded.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from server.api.problems import ApiProblemError
from server.context import ServiceContext
from server.db.models import Role, Team, User
from server.services import accounts
from server.services.audit import Actor


def get_ctx(request: Request) -> ServiceContext:
    ctx: ServiceContext = request.app.state.ctx
    return ctx


Ctx = Annotated[ServiceContext, Depends(get_ctx)]


def _read_session(ctx: Ctx) -> Iterator[Session]:
    with ctx.db.read() as session:
        yield session


def _write_session(ctx: Ctx) -> Iterator[Session]:
    with ctx.db.write_sessions() as session, session.begin():
        yield session


ReadSession = Annotated[Session, Depends(_read_session, scope="function")]
WriteSession = Annotated[Session, Depends(_write_session, scope="function")]

bearer = HTTPBearer(auto_error=False, description="an API token: `Authorization: Bearer lbd_...`")


@dataclass(frozen=True)
class Principal:
    """The authenticated user, detached from any session."""

    user_id: int
    name: str
    role: Role
    team_id: int | None
    team: str | None

    @property
    def is_organizer(self) -> bool:
        return self.role is Role.ORGANIZER

    @property
    def actor(self) -> Actor:
        return Actor(label=f"user:{self.user_id}:{self.name}", user_id=self.user_id)


def _principal(
    ctx: Ctx, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]
) -> Principal | None:
    if credentials is None:
        return None
    with ctx.db.read() as session:
        user: User | None = accounts.authenticate(session, credentials.credentials)
        if user is None:
            raise ApiProblemError(401, "invalid_token", "the token is unknown or revoked")
        team: Team | None = user.team
        return Principal(
            user_id=user.id,
            name=user.name,
            role=user.role,
            team_id=user.team_id,
            team=team.name if team else None,
        )


def _required(principal: Annotated[Principal | None, Depends(_principal)]) -> Principal:
    if principal is None:
        raise ApiProblemError(401, "unauthenticated", "this endpoint needs an API token")
    return principal


def _organizer(principal: Annotated[Principal, Depends(_required)]) -> Principal:
    if not principal.is_organizer:
        raise ApiProblemError(403, "organizer_only", "only organizers may do this")
    return principal


Viewer = Annotated[Principal | None, Depends(_principal)]
CurrentUser = Annotated[Principal, Depends(_required)]
Organizer = Annotated[Principal, Depends(_organizer)]
