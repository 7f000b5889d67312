"""Request dependencies: the service context and who is asking.

Database work happens INSIDE the route function, in ``with ctx.db.read() as session:`` or
``with ctx.db.write() as session:`` blocks; :meth:`server.db.engine.Database.write` is the one
place that commits, once per request. Sessions are deliberately not yield-dependencies: FastAPI
runs a sync dependency's exit code as a separate thread-pool task, so a transaction (SQLite's write
lock, a PostgreSQL row lock) or a pooled connection would stay held after the route returned until
a pool thread is free to commit it -- and under load every pool thread can be waiting for exactly
that lock or connection (a starvation deadlock, found by the 50-concurrent-uploads test). Work
registered with :func:`server.db.hooks.after_commit` (dispatching an evaluation) runs only after
the commit succeeded.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.concurrency import run_in_threadpool

from server.api.openapi import OPTIONAL_SCHEME
from server.api.problems import ApiProblemError
from server.context import ServiceContext
from server.services import accounts
from server.services.principal import Principal


async def get_ctx(request: Request) -> ServiceContext:
    ctx: ServiceContext = request.app.state.ctx
    return ctx


Ctx = Annotated[ServiceContext, Depends(get_ctx)]


bearer = HTTPBearer(auto_error=False, description="an API token: `Authorization: Bearer lbd_...`")


def _identify(ctx: ServiceContext, token: str) -> Principal | None:
    with ctx.db.read() as session:
        return accounts.identify(session, token)


#: the same scheme where a token is optional (public endpoints that show more to some callers);
#: ``server.api.openapi`` documents it as "HTTPBearer, or none"
optional_bearer = HTTPBearer(
    auto_error=False,
    scheme_name=OPTIONAL_SCHEME,
    description="an API token, optional here: `Authorization: Bearer lbd_...`",
)


async def _principal(
    ctx: Ctx, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]
) -> Principal | None:
    return await _resolve(ctx, credentials)


async def _viewer(
    ctx: Ctx, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(optional_bearer)]
) -> Principal | None:
    return await _resolve(ctx, credentials)


async def _resolve(
    ctx: ServiceContext, credentials: HTTPAuthorizationCredentials | None
) -> Principal | None:
    # async, so that an anonymous request (a public leaderboard) never waits for a pool thread;
    # the token lookup itself runs in the thread pool like every other database access
    if credentials is None:
        return None
    found = await run_in_threadpool(_identify, ctx, credentials.credentials)
    if found is None:
        raise ApiProblemError(401, "invalid_token", "the token is unknown or revoked")
    return found


async def _required(principal: Annotated[Principal | None, Depends(_principal)]) -> Principal:
    if principal is None:
        raise ApiProblemError(401, "unauthenticated", "this endpoint needs an API token")
    return principal


async def _organizer(principal: Annotated[Principal, Depends(_required)]) -> Principal:
    if not principal.is_organizer:
        raise ApiProblemError(403, "organizer_only", "only organizers may do this")
    return principal


Viewer = Annotated[Principal | None, Depends(_viewer)]
CurrentUser = Annotated[Principal, Depends(_required)]
Organizer = Annotated[Principal, Depends(_organizer)]
