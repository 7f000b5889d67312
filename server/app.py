"""The application factory: ``create_app(settings)`` builds the FastAPI app (API + pages).

It neither migrates the database nor starts workers: ``lbd serve`` does that before serving, and
tests build apps around their own database and dispatcher.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import anyio.to_thread
from fastapi import FastAPI

import server.web.errors
import server.web.routes
from server.api import body_limit, nul_guard, openapi, problems
from server.api.routes import accounts, competitions, leaderboards, organizer, submissions, system
from server.context import ServiceContext
from server.db.engine import Database
from server.evaluation.versions import package_version
from server.queue.dispatch import Dispatcher
from server.settings import Settings

DESCRIPTION = """Evaluation server for Learning-by-Doing style control competitions.

Authenticate with `Authorization: Bearer <token>`. Every error is RFC 9457
`application/problem+json` with a stable `code`; a rejected upload's `code` is the rule it broke
and `location` says where. A submission's verdict is data (200), not an HTTP error.
"""


def create_app(
    settings: Settings,
    *,
    database: Database | None = None,
    dispatcher: Dispatcher | None = None,
    context: ServiceContext | None = None,
) -> FastAPI:
    ctx = context or ServiceContext.build(settings, db=database, dispatcher=dispatcher)

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        # the thread pool that runs sync routes and dependencies (anyio's default limiter)
        anyio.to_thread.current_default_thread_limiter().total_tokens = settings.api_threads
        yield

    app = FastAPI(
        title="lbd-eval",
        version=package_version(),
        description=DESCRIPTION,
        openapi_url="/openapi.json",
        lifespan=lifespan,
    )
    app.state.ctx = ctx
    problems.install(app)
    server.web.errors.install(app)  # unknown page URLs get an HTML page in a browser
    body_limit.install(app, settings.max_upload_bytes)
    nul_guard.install(app)
    for router in (
        system.router,
        accounts.router,
        competitions.router,
        submissions.router,
        leaderboards.router,
        organizer.router,
    ):
        app.include_router(router)
    app.include_router(server.web.routes.router)
    openapi.install(app)
    return app
