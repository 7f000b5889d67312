"""Refuse a NUL character in a request's path or query before any route sees it.

Path and query parameters are looked up in the database, and PostgreSQL text refuses NUL (the
driver raises, the request was a 500). No name in this service holds one, so a path with a NUL
names nothing (404) and a query parameter with one is invalid (422), both problem+json. Bodies
are checked by their schemas (``server.api.params.NO_NUL``).
"""

from __future__ import annotations

from typing import Any

from starlette.types import ASGIApp, Receive, Scope, Send

from server.api.problems import problem_response


class NulGuard:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            path: str = scope.get("path", "")
            if "\0" in path:
                response = problem_response(
                    404, "not_found", "no resource has a NUL character in its name", instance=None
                )
                await response(scope, receive, send)
                return
            if b"%00" in scope.get("query_string", b""):
                response = problem_response(
                    422,
                    "request_invalid",
                    "a query parameter contains a NUL character",
                    instance=path,
                )
                await response(scope, receive, send)
                return
        await self.app(scope, receive, send)


def install(app: Any) -> None:
    app.add_middleware(NulGuard)
