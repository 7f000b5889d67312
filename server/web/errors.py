"""Errors on page URLs answered as pages: a browser that opens an unknown address (or a page URL
with a malformed part, such as ``/submissions/abc``) gets an HTML "not found" page with the site's
navigation, not the API's JSON.

The API's answers do not change: anything under ``/api/``, any ``.json`` URL and every client that
does not ask for HTML still gets the problem+json that :mod:`server.api.problems` makes. This wraps
that handler rather than replacing it.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import Response

Handler = Callable[[Request, Exception], Awaitable[Response]]


def wants_page(request: Request) -> bool:
    """A browser asking for a page (not the API, not the pages' own JSON)."""
    path = request.url.path
    if path.startswith(("/api/", "/openapi", "/docs", "/redoc")) or path.endswith(".json"):
        return False
    if request.method not in ("GET", "HEAD"):
        return False
    return "text/html" in request.headers.get("accept", "")


def _page(request: Request, status: int, title: str, detail: str) -> Response:
    from server.web import routes  # the pages' helpers (imported late: routes imports a lot)
    from server.web import session as web_session

    ctx = routes.app_context(request)
    web = web_session.current(ctx, request)
    with ctx.db.read() as session:
        return routes.message_page(
            session, web, status, title, detail, link_url="/", link_text="Go to the front page"
        )


def install(app: FastAPI) -> None:
    """Answer 404s and malformed page URLs with pages; call after ``problems.install``."""
    api_http: Handler | None = app.exception_handlers.get(StarletteHTTPException)  # type: ignore[assignment]
    api_validation: Handler | None = app.exception_handlers.get(RequestValidationError)  # type: ignore[assignment]

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> Response:
        if exc.status_code == 404 and wants_page(request):
            return await run_in_threadpool(
                _page, request, 404, "Page not found", "There is no page at this address."
            )
        assert api_http is not None
        return await api_http(request, exc)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> Response:
        if wants_page(request):
            return await run_in_threadpool(
                _page, request, 404, "Page not found", "There is no page at this address."
            )
        assert api_validation is not None
        return await api_validation(request, exc)
