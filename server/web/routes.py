"""The HTML pages' routes; included by the app factory.

Every route fetches rows through the service layer (or :mod:`server.web.queries`), applies the
visibility rules, builds view data and renders it with :mod:`leaderboard.pages`. Routes are plain
``def``: FastAPI runs them in its thread pool, so database reads and plot rendering never block
the event loop. Pages that change state are POST forms with a CSRF token; a signed-in browser is
a cookie session (:mod:`server.web.session`).
"""

from __future__ import annotations

import io
from collections.abc import Callable
from typing import Annotated, Any
from urllib.parse import urlencode

from fastapi import APIRouter, Form, Query, Request
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from leaderboard import pages, urls
from leaderboard.frame import Frame, Viewer
from leaderboard.plots.cache import PlotCache
from leaderboard.plots.render import FORMATS, MEDIA_TYPES
from leaderboard.static_files import asset
from server.api.params import DbId
from server.api.problems import ApiProblemError
from server.api.uploads import UPLOAD_BODY, UploadForm, read_upload, upload_slot
from server.boards import cache, generation
from server.boards.cache import BoardPage
from server.context import ServiceContext
from server.db.base import utcnow
from server.db.models import Competition, EvaluationState, Phase
from server.plots import data as plot_data
from server.plots import stored as stored_plots
from server.services import phases as phase_service
from server.services import reruns
from server.services import submissions as submission_service
from server.services.errors import ServiceError
from server.services.sessions import Refused
from server.web import (
    board_view,
    flash,
    organizer_view,
    overview_view,
    participant_view,
    queries,
    submission_view,
)
from server.web import session as web_session
from server.web.session import WebSession

router = APIRouter(include_in_schema=False)

SECURITY_HEADERS = {
    "Content-Security-Policy": (
        "default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self'; "
        "connect-src 'self'; form-action 'self'; frame-ancestors 'none'; base-uri 'none'"
    ),
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "same-origin",
    "X-Frame-Options": "DENY",
}
_plot_caches: dict[str, PlotCache] = {}


# ------------------------------------------------------------------------------------ helpers


def _ctx(request: Request) -> ServiceContext:
    ctx: ServiceContext = request.app.state.ctx
    return ctx


def _frame(
    session: Session,
    web: WebSession,
    notice: str = "",
    *,
    request: Request | None = None,
    comp: Competition | None = None,
) -> Frame:
    """The page chrome: the boards menu of ``comp``, or, on a page of no one competition (``/me``,
    sign-in), of the server's competition if it hosts only one. With ``request``, the outcome of
    the viewer's last action is shown (and the response made by :func:`_html` with the same
    ``request`` clears it)."""
    if comp is None:
        hosted = queries.competitions(session)
        comp = hosted[0] if len(hosted) == 1 else None
    infos = board_view.phase_infos(session, comp)
    p = web.principal
    shown = flash.take(request) if request is not None else None
    return Frame(
        competition=comp.title if comp is not None else "",
        competition_url=urls.competition(comp.slug) if comp is not None else "",
        viewer=Viewer(p.name, p.team, p.role.value) if p is not None else None,
        boards=board_view.tabs(infos),
        csrf=web.csrf,
        notice=notice,
        message=shown.text if shown is not None else "",
        message_is_error=shown is not None and shown.is_error,
    )


def _html(
    body: str, status: int = 200, *, private: bool = True, request: Request | None = None
) -> HTMLResponse:
    headers = dict(SECURITY_HEADERS)
    headers["Cache-Control"] = "no-store" if private else "no-cache"
    response = HTMLResponse(body, status_code=status, headers=headers)
    if request is not None and flash.pending(request):
        flash.clear(response)  # shown once
    return response


def _done(request: Request, url: str, kind: flash.Kind, text: str) -> RedirectResponse:
    """Redirect after a form action; the next page says ``text`` (an error if ``kind``)."""
    response = RedirectResponse(url, status_code=303)
    flash.attach(response, request, kind, text)
    return response


def _json(data: dict[str, Any]) -> JSONResponse:
    return JSONResponse(data, headers={"Cache-Control": "no-store", **SECURITY_HEADERS})


def _message(
    session: Session, web: WebSession, status: int, title: str, detail: str, **link: str
) -> HTMLResponse:
    body = pages.render_message(
        _frame(session, web), title=title, detail=detail, status=status, **link
    )
    return _html(body, status)


#: for :mod:`server.web.errors`, which answers unknown page URLs with a page
app_context = _ctx
message_page = _message


def _not_found(session: Session, web: WebSession, what: str) -> HTMLResponse:
    return _message(session, web, 404, "Not found", f"There is no {what} here.")


def _sign_in_redirect(request: Request) -> RedirectResponse:
    target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
    return RedirectResponse(f"{urls.sign_in()}?{urlencode({'next': target})}", status_code=303)


def _safe_next(next_url: str) -> str:
    """Only local paths: never redirect a signed-in browser to another site."""
    if next_url.startswith("/") and not next_url.startswith("//") and "\\" not in next_url:
        return next_url
    return urls.me()


def _phase(session: Session, slug: str | None, track: str, phase: str) -> Phase | None:
    """The phase ``track``/``phase`` of the competition ``slug`` (None: the first one)."""
    comp = queries.competition(session, slug)
    if comp is None:
        return None
    try:
        return phase_service.find_phase(session, comp.slug, track, phase)
    except ServiceError:
        return None


#: A phase as an upload names it: its id, or (the URLs and form values of one competition per
#: server) ``(track, phase)`` of the first competition.
PhaseRef = int | tuple[str, str] | None


def _phase_of(session: Session, ref: PhaseRef) -> Phase | None:
    if isinstance(ref, int):
        try:
            return phase_service.get_phase(session, ref)
        except ServiceError:
            return None
    if ref is None:
        return None
    return _phase(session, None, *ref)


def _picked(value: str) -> PhaseRef:
    """The upload form's ``phase`` field: a phase id (or ``track/phase`` from a page served
    before competitions had their own URLs)."""
    if value.isascii() and value.isdigit() and len(value) < 19:
        return int(value)
    track, slash, phase = value.partition("/")
    return (track, phase) if slash else None


def _csrf_refused(request: Request, web: WebSession, submitted: str) -> bool:
    return web.principal is None or not web_session.csrf_ok(
        request.cookies.get(web_session.COOKIE), submitted
    )


# ------------------------------------------------------------------------------------ static


@router.get("/static/{name}")
def static_file(name: str) -> Response:
    found = asset(name)
    if found is None:
        return Response("not found", status_code=404, media_type="text/plain")
    return Response(
        found.body,
        media_type=found.media_type,
        headers={"Cache-Control": "public, max-age=31536000, immutable", "ETag": found.digest},
    )


# ------------------------------------------------------------------------------------ boards


def _cached_board(
    request: Request, session: Session, phase: Phase, *, organizer: bool
) -> BoardPage:
    """The phase's board and rendered table as ``organizer`` (or anyone else) sees it, computed
    once per board generation and kept per process (:class:`server.boards.cache.BoardPages`)."""
    ctx = _ctx(request)
    # the generation first: the board served is at least as new as every change committed before
    current = generation.read(session, phase.id)

    def build() -> BoardPage:
        built = board_view.build(ctx, session, phase, organizer=organizer).search("")
        return BoardPage(current, built, pages.render_board_region(built))

    return cache.pages_of(request.app.state, enabled=ctx.boards.enabled).get(
        (phase.id, organizer), current, build
    )


def _board_page(request: Request, phase: Phase | None, q: str, session: Session) -> HTMLResponse:
    ctx = _ctx(request)
    web = web_session.current(ctx, request)
    if phase is None:
        return _not_found(session, web, "such leaderboard")
    organizer = web.organizer
    cached = _cached_board(request, session, phase, organizer=organizer)
    notice = board_view.organizer_notice(phase, organizer)
    frame = _frame(session, web, notice, comp=phase.track.competition)
    team = web.principal.team if web.principal is not None else None
    if q.strip():
        board = cached.board.search(q)
        body = pages.render_board(board, frame, mine=pages.my_row(board, team))
    else:
        mine = pages.my_row(cached.board, team)
        body = pages.render_board(cached.board, frame, region=cached.region, mine=mine)
    return _html(body, private=web.principal is not None)


def _overview(
    request: Request, session: Session, web: WebSession, comp: Competition
) -> HTMLResponse:
    page = overview_view.build(
        _ctx(request),
        session,
        comp,
        utcnow(),
        site_url=str(request.base_url),
        board_of=lambda phase: _cached_board(request, session, phase, organizer=False).board,
        signed_in=web.principal is not None,
    )
    frame = _frame(session, web, request=request, comp=comp)
    return _html(
        pages.render_overview(page, frame), private=web.principal is not None, request=request
    )


@router.get("/", response_class=HTMLResponse)
def home(request: Request) -> HTMLResponse:
    """The server's front page: the list of its competitions. A server hosting one shows that
    one's overview here (the page its participants have always had at ``/``)."""
    ctx = _ctx(request)
    web = web_session.current(ctx, request)
    with ctx.db.read() as session:
        hosted = queries.competitions(session)
        if len(hosted) == 1:
            return _overview(request, session, web, hosted[0])
        frame = _frame(session, web, request=request)
        if not hosted:
            return _html(pages.render_home(frame), request=request)
        listed = overview_view.listing(session, utcnow())
        return _html(
            pages.render_competitions(listed, frame),
            private=web.principal is not None,
            request=request,
        )


@router.get("/c/{slug}/", response_class=HTMLResponse)
def overview(request: Request, slug: str) -> HTMLResponse:
    """A competition's overview: each track's task, scoring, timeline, rules, data and how to
    take part (the boards are one click away)."""
    ctx = _ctx(request)
    web = web_session.current(ctx, request)
    with ctx.db.read() as session:
        comp = queries.competition(session, slug)
        if comp is None:
            return _not_found(session, web, f"competition {slug}")
        return _overview(request, session, web, comp)


@router.get("/c/{slug}/tracks/{track}/phases/{phase}", response_class=HTMLResponse)
def board(
    request: Request,
    slug: str,
    track: str,
    phase: str,
    q: Annotated[str, Query(max_length=200)] = "",
) -> HTMLResponse:
    with _ctx(request).db.read() as session:
        return _board_page(request, _phase(session, slug, track, phase), q, session)


@router.get("/c/{slug}/tracks/{track}/phases/{phase}/status.json")
def board_status(request: Request, slug: str, track: str, phase: str) -> JSONResponse:
    """Polled by the page while evaluations run: how many are active and a results version
    (for a board whose scores the viewer cannot see: none active, a version that only changes
    with promotion or publication)."""
    ctx = _ctx(request)
    organizer = web_session.current(ctx, request).organizer
    with ctx.db.read() as session:
        found = _phase(session, slug, track, phase)
        if found is None:
            return JSONResponse({"detail": "no such phase"}, status_code=404)
        rs = queries.official(session, found.id)
        active, version = board_view.activity(session, found, rs, organizer=organizer)
        return _json({"active": active, "version": version})


def _legacy(request: Request) -> Response:
    """A page URL of one competition per server: the same page of the first competition (308, so
    a form's POST is repeated there with its body; links already shared keep working)."""
    ctx = _ctx(request)
    with ctx.db.read() as session:
        comp = queries.competition(session)
        if comp is None:
            return _not_found(session, web_session.current(ctx, request), "such page")
        target = urls.legacy_target(comp.slug, request.url.path)
    query = f"?{request.url.query}" if request.url.query else ""
    return RedirectResponse(target + query, status_code=308)


for _pattern in urls.LEGACY_PATTERNS:
    router.add_api_route(_pattern, _legacy, methods=["GET", "POST"], include_in_schema=False)


# ------------------------------------------------------------------------------------ submissions


@router.get("/submissions/{submission_id}", response_class=HTMLResponse)
def submission_page(
    request: Request,
    submission_id: DbId,
    trajectory: Annotated[str, Query(max_length=200)] = "",
    instance: Annotated[str, Query(max_length=200)] = "",
) -> HTMLResponse:
    ctx = _ctx(request)
    web = web_session.current(ctx, request)
    with ctx.db.read() as session:
        submission = queries.submission_with_context(session, submission_id)
        seen = submission_view.access(session, submission, web) if submission else None
        if submission is None or seen is None:
            return _not_found(session, web, f"submission {submission_id}")
        page = submission_view.build(
            ctx, session, submission, web, seen, chosen=trajectory or instance
        )
        frame = _frame(session, web, request=request, comp=submission.phase.track.competition)
        return _html(pages.render_submission(page, frame), request=request)


@router.get("/submissions/{submission_id}/progress.json")
def submission_progress(request: Request, submission_id: DbId) -> JSONResponse:
    ctx = _ctx(request)
    web = web_session.current(ctx, request)
    with ctx.db.read() as session:
        submission = queries.submission_with_context(session, submission_id)
        if submission is None or submission_view.access(session, submission, web) is None:
            return JSONResponse({"detail": "not found"}, status_code=404)
        return _json(submission_view.progress(session, submission, web))


def _plot_cache(ctx: ServiceContext) -> PlotCache:
    root = ctx.settings.data_dir / "plots"
    key = str(root.resolve())
    if key not in _plot_caches:
        _plot_caches[key] = PlotCache(root)
    return _plot_caches[key]


@router.get("/submissions/{submission_id}/plots/{plot}")
def plot(
    request: Request,
    submission_id: DbId,
    plot: str,
    item: Annotated[str | None, Query(max_length=200)] = None,
) -> Response:
    """One plot image of the submission's shown evaluation, served from this process's disk cache:
    filled from the image the worker stored with the result, or (a plot not in the page's default
    set, a result recorded without images) drawn here once."""
    kind, _, fmt = plot.rpartition(".")
    ctx = _ctx(request)
    web = web_session.current(ctx, request)
    with ctx.db.read() as session:
        submission = queries.submission_with_context(session, submission_id)
        seen = submission_view.access(session, submission, web) if submission else None
        evaluation = (
            queries.evaluation_for(session, submission, organizer=web.organizer)
            if submission
            else None
        )
        if (
            submission is None
            or seen is None
            or not seen.scores
            or evaluation is None
            or evaluation.state is not EvaluationState.DONE
            or fmt not in FORMATS
        ):
            return Response("no such plot", status_code=404, media_type="text/plain")
        track = submission.phase.track.name
        if kind not in plot_data.KINDS.get(track, ()) or (kind in plot_data.ITEM_KINDS) != (
            item is not None
        ):
            return Response("no such plot", status_code=404, media_type="text/plain")
        comp = submission.phase.track.competition
        evaluation_id = evaluation.id
        phase = submission.phase

        def render() -> bytes:
            stored = stored_plots.load(session, evaluation_id, kind, item or "", fmt)
            if stored is not None:
                return stored
            bundle = ctx.bundle(comp.bundle_path, comp.bundle_checksum)
            if kind in plot_data.ITEM_KINDS:
                row = queries.item_result(session, evaluation_id, item or "")
                rows = [row] if row is not None else []
            else:
                series = kind in plot_data.SERIES_KINDS
                rows = queries.item_results(session, evaluation_id, with_series=series)
            return plot_data.render(
                bundle, track, kind, rows, fmt, item, phase=phase.name, budgets=phase.budgets
            )

        try:
            path = _plot_cache(ctx).get_or_render(str(evaluation_id), kind, fmt, render, item=item)
        except plot_data.PlotUnavailableError as exc:
            return Response(str(exc), status_code=404, media_type="text/plain")
    return FileResponse(
        path,
        media_type=MEDIA_TYPES[fmt],
        headers={"Cache-Control": "private, max-age=3600", "X-Content-Type-Options": "nosniff"},
    )


# ------------------------------------------------------------------------------------ sign in


@router.get("/sign-in", response_class=HTMLResponse)
def sign_in_page(request: Request, next: str = "") -> HTMLResponse:
    ctx = _ctx(request)
    web = web_session.current(ctx, request)
    with ctx.db.read() as session:
        return _html(pages.render_sign_in(_frame(session, web), next_url=_safe_next(next)))


@router.post("/sign-in", response_class=HTMLResponse)
def sign_in(
    request: Request,
    token: Annotated[str, Form(max_length=400)],
    next: Annotated[str, Form(max_length=2000)] = "",
) -> Response:
    ctx = _ctx(request)
    session_token = web_session.sign_in(ctx, token)
    if isinstance(session_token, Refused):
        error = (
            "This account has been deactivated by the organizers: its tokens no longer work."
            if session_token is Refused.DEACTIVATED
            else "That token is not valid (unknown or revoked). Check it and try again."
        )
        with ctx.db.read() as session:
            body = pages.render_sign_in(
                _frame(session, WebSession(None, "")), error=error, next_url=_safe_next(next)
            )
        return _html(body, 401)
    response = RedirectResponse(_safe_next(next), status_code=303)
    response.set_cookie(
        web_session.COOKIE,
        session_token,
        max_age=web_session.max_age_s(ctx),
        httponly=True,
        samesite="lax",
        secure=request.url.scheme == "https",
        path="/",
    )
    return response


@router.post("/sign-out")
def sign_out(request: Request, csrf: Annotated[str, Form(max_length=200)] = "") -> Response:
    ctx = _ctx(request)
    token = request.cookies.get(web_session.COOKIE)
    if token and web_session.csrf_ok(token, csrf):
        web_session.sign_out(ctx, token)
    response = RedirectResponse(urls.home(), status_code=303)
    response.delete_cookie(web_session.COOKIE, path="/")
    return response


# ------------------------------------------------------------------------------------ participant


def _me_response(
    request: Request, web: WebSession, *, status: int = 200, **kwargs: Any
) -> HTMLResponse:
    ctx = _ctx(request)
    assert web.principal is not None
    with ctx.db.read() as session:
        page = participant_view.build(
            ctx,
            session,
            web.principal,
            utcnow(),
            board_of=lambda phase: _cached_board(request, session, phase, organizer=False).board,
            **kwargs,
        )
        frame = _frame(session, web, request=request)
        body = pages.render_me(page, frame, version=participant_view.version(page.submissions))
    return _html(body, status, request=request)


@router.get("/me", response_class=HTMLResponse)
def me(request: Request) -> Response:
    web = web_session.current(_ctx(request), request)
    if web.principal is None:
        return _sign_in_redirect(request)
    return _me_response(request, web)


@router.get("/me/status.json")
def me_status(request: Request) -> JSONResponse:
    ctx = _ctx(request)
    web = web_session.current(ctx, request)
    if web.principal is None:
        return JSONResponse({"detail": "sign in"}, status_code=401)
    with ctx.db.read() as session:
        subs = participant_view.my_submissions(session, web.principal.team_id)
    active = sum(1 for s in subs if s.active)
    return _json({"active": active, "version": participant_view.version(subs)})


async def _upload(request: Request, ref: PhaseRef, *, picked: bool) -> Response:
    """An upload from a page: the same service calls (and so the same errors) as the API's.

    The session is checked before the body is read (:mod:`server.api.uploads`); with ``picked``
    the phase comes from the form's ``phase`` field (its id)."""
    ctx = _ctx(request)
    web = await run_in_threadpool(web_session.current, ctx, request)
    if web.principal is None:
        return _sign_in_redirect(request)
    user = web.principal
    try:
        async with upload_slot(user.user_id, ctx.settings.max_concurrent_uploads):
            form = await read_upload(request, max_bytes=ctx.settings.max_upload_bytes)
            if picked:
                ref = _picked(form.fields.get("phase", "")[:200])
            return await run_in_threadpool(_accept_form, request, web, ref, form)
    except ApiProblemError as error:
        refused = ServiceError(error.detail, code=error.code)
        refused.status = error.status
        return await run_in_threadpool(_refused, request, web, ref, refused, with_policy=False)


def _refused(
    request: Request, web: WebSession, ref: PhaseRef, error: ServiceError, *, with_policy: bool
) -> HTMLResponse:
    """/me again, with the refused upload's problem and the phase it was for still picked."""
    ctx = _ctx(request)
    with ctx.db.read() as session:
        found = _phase_of(session, ref)
        track, phase = (found.track.name, found.name) if found is not None else ("", "")
        policy = (
            participant_view.image_policy(ctx, found.track.competition)
            if with_policy and found is not None
            else None
        )
    problem = participant_view.problem_of(error, track, phase, policy)
    chosen = str(found.id) if found is not None else ""
    return _me_response(request, web, status=error.status, problem=problem, chosen=chosen)


def _accept_form(request: Request, web: WebSession, ref: PhaseRef, form: UploadForm) -> Response:
    ctx = _ctx(request)
    if _csrf_refused(request, web, form.fields.get("csrf", "")[:200]):
        with ctx.db.read() as session:
            return _message(session, web, 403, "Form expired", "Reload the page and try again.")
    user = web.principal
    assert user is not None
    try:
        uploaded = submission_service.upload(
            ctx,
            lambda session: _phase_of(session, ref),
            io.BytesIO(form.data),
            form.filename,
            user_id=user.user_id,
            team_id=user.team_id,
            actor=user.actor,
        )
    except ServiceError as error:
        return _refused(request, web, ref, error, with_policy=True)
    if uploaded is None:
        with ctx.db.read() as session:
            return _not_found(session, web, "such phase")
    return RedirectResponse(urls.submission(uploaded.accepted.submission_id), status_code=303)


@router.post("/me/submissions", response_class=HTMLResponse, openapi_extra=UPLOAD_BODY)
async def upload_chosen(request: Request) -> Response:
    """The upload form of /me: one file, and the phase picked beside it (by id)."""
    return await _upload(request, None, picked=True)


@router.post(
    "/me/phases/{phase_id}/submissions", response_class=HTMLResponse, openapi_extra=UPLOAD_BODY
)
async def upload(request: Request, phase_id: DbId) -> Response:
    """An upload to one phase, by its id (for scripts; the page's form picks the phase)."""
    return await _upload(request, phase_id, picked=False)


@router.post(
    "/me/tracks/{track}/phases/{phase}/submissions",
    response_class=HTMLResponse,
    openapi_extra=UPLOAD_BODY,
)
async def upload_legacy(request: Request, track: str, phase: str) -> Response:
    """An upload to a phase of the first competition by its names (the scripts of one
    competition per server; served here rather than redirected, so the file is sent once)."""
    return await _upload(request, (track, phase), picked=False)


@router.post("/me/submissions/{submission_id}/cancel")
def cancel_mine(
    request: Request, submission_id: DbId, csrf: Annotated[str, Form(max_length=200)] = ""
) -> Response:
    """A team cancels its own submission while it waits or runs. One still waiting gets its
    upload back; a running one's is spent (it used the workers' time)."""
    ctx = _ctx(request)
    web = web_session.current(ctx, request)
    if web.principal is None:
        return _sign_in_redirect(request)
    if _csrf_refused(request, web, csrf):
        with ctx.db.read() as session:
            return _message(session, web, 403, "Form expired", "Reload the page and try again.")
    user = web.principal
    back = urls.me()
    with ctx.db.write() as session:
        submission = queries.submission_with_context(session, submission_id)
        if submission is None or submission.team_id != user.team_id:
            return _not_found(session, web, f"submission {submission_id} of your team")
        evaluation = queries.evaluation_for(session, submission, organizer=False)
        state = submission_view.state_of(submission, evaluation)
        if state not in ("queued", "running"):
            return _done(
                request,
                back,
                "error",
                f"Submission {submission_id} was not cancelled: it is {state}, and only a "
                "submission that is waiting or running can be cancelled.",
            )
        queued = state == "queued"
        try:
            submission_service.cancel(session, submission, refund=queued, actor=user.actor)
        except ServiceError as error:
            return _done(request, back, "error", f"Not cancelled: {error.detail}.")
    spent = "its upload was given back" if queued else "it had started, so its upload is spent"
    return _done(request, back, "ok", f"Submission {submission_id} is cancelled; {spent}.")


# ------------------------------------------------------------------------------------ organizer


def _organizer_gate(request: Request, web: WebSession) -> Response | None:
    if web.principal is None:
        return _sign_in_redirect(request)
    if not web.organizer:
        with _ctx(request).db.read() as session:
            return _message(session, web, 403, "Organizers only", "This page is for organizers.")
    return None


def _organizer_phase_page(
    request: Request,
    slug: str,
    track: str,
    phase: str,
    render: Callable[[Session, WebSession, Phase], Response],
) -> Response:
    """An organizer's page of one phase: signed in as an organizer, the phase found, then
    ``render`` in one read transaction (else the sign-in redirect, the 403 or the 404)."""
    ctx = _ctx(request)
    web = web_session.current(ctx, request)
    refused = _organizer_gate(request, web)
    if refused is not None:
        return refused
    with ctx.db.read() as session:
        found = _phase(session, slug, track, phase)
        if found is None:
            return _not_found(session, web, "such phase")
        return render(session, web, found)


@router.get("/organizer", response_class=HTMLResponse)
def organizer(request: Request) -> Response:
    ctx = _ctx(request)
    web = web_session.current(ctx, request)
    refused = _organizer_gate(request, web)
    if refused is not None:
        return refused
    with ctx.db.read() as session:
        page = organizer_view.status(ctx, session, utcnow())
        frame = _frame(session, web, request=request)
        return _html(pages.render_status(page, frame), request=request)


@router.get("/c/{slug}/organizer", response_class=HTMLResponse)
def competition_organizer(request: Request, slug: str) -> Response:
    """The organizer page of one competition: its evaluations and its phases' result sets."""
    ctx = _ctx(request)
    web = web_session.current(ctx, request)
    refused = _organizer_gate(request, web)
    if refused is not None:
        return refused
    with ctx.db.read() as session:
        comp = queries.competition(session, slug)
        if comp is None:
            return _not_found(session, web, f"competition {slug}")
        page = organizer_view.status(ctx, session, utcnow(), comp)
        frame = _frame(session, web, request=request, comp=comp)
        return _html(pages.render_status(page, frame), request=request)


@router.get("/organizer/status.json")
def organizer_status(request: Request) -> JSONResponse:
    ctx = _ctx(request)
    web = web_session.current(ctx, request)
    if not web.organizer:
        return JSONResponse({"detail": "organizers only"}, status_code=403)
    with ctx.db.read() as session:
        return _json({"active": 1, "version": queries.status_version(session)})


@router.get(
    "/c/{slug}/organizer/tracks/{track}/phases/{phase}/result-sets", response_class=HTMLResponse
)
def result_sets(
    request: Request,
    slug: str,
    track: str,
    phase: str,
    diff_from: Annotated[DbId | None, Query(alias="from")] = None,
    diff_to: Annotated[DbId | None, Query(alias="to")] = None,
) -> Response:
    def render(session: Session, web: WebSession, found: Phase) -> Response:
        page = organizer_view.result_sets(session, found, diff_from=diff_from, diff_to=diff_to)
        frame = _frame(session, web, request=request, comp=found.track.competition)
        return _html(pages.render_result_sets(page, frame), request=request)

    return _organizer_phase_page(request, slug, track, phase, render)


@router.get(
    "/c/{slug}/organizer/tracks/{track}/phases/{phase}/result-sets/publish",
    response_class=HTMLResponse,
)
def publish_confirmation(request: Request, slug: str, track: str, phase: str) -> Response:
    """What publishing will show, and the one button that does it (it cannot be undone)."""

    def render(session: Session, web: WebSession, found: Phase) -> Response:
        page = organizer_view.result_sets(session, found, diff_from=None, diff_to=None)
        frame = _frame(session, web, comp=found.track.competition)
        return _html(pages.render_publish_confirmation(page, frame))

    return _organizer_phase_page(request, slug, track, phase, render)


@router.post("/c/{slug}/organizer/tracks/{track}/phases/{phase}/result-sets/{action}")
def result_set_action(
    request: Request,
    slug: str,
    track: str,
    phase: str,
    action: str,
    csrf: Annotated[str, Form(max_length=200)] = "",
    result_set: Annotated[DbId | None, Form()] = None,
    confirm: Annotated[str, Form(max_length=10)] = "",
) -> Response:
    """Rerun the phase into a new result set, promote a result set to official, or publish the
    phase's official scores (after the confirmation page); all audited by the service layer."""
    ctx = _ctx(request)
    web = web_session.current(ctx, request)
    refused = _organizer_gate(request, web)
    if refused is not None:
        return refused
    assert web.principal is not None
    if _csrf_refused(request, web, csrf):
        with ctx.db.read() as session:
            return _message(session, web, 403, "Form expired", "Reload the page and try again.")
    back = urls.result_sets(slug, track, phase)
    if action == "publish" and confirm != "yes":
        return RedirectResponse(urls.publish_confirmation(slug, track, phase), status_code=303)
    what = {"promote": "Not promoted", "rerun": "No rerun started", "publish": "Not published"}
    kind: flash.Kind = "ok"
    try:
        with ctx.db.write() as session:
            found = _phase(session, slug, track, phase)
            if found is None:
                return _not_found(session, web, "such phase")
            if action == "promote" and result_set is not None:
                rs = reruns.get_result_set(session, result_set)
                if rs.phase_id != found.id:
                    raise ServiceError(
                        "that result set belongs to another phase", code="wrong_phase"
                    )
                done = reruns.promote(
                    session, ctx.settings, ctx.dispatcher, rs, web.principal.actor
                )
                if done.promoted:
                    text = f"Result set {rs.id} is now official" + (
                        " and published, as the phase was." if rs.published else "."
                    )
                else:
                    kind = "error"
                    text = (
                        f"Not promoted: {reruns.lacking_text(done.missing, rs.id)}; queued "
                        "into it now. Promote it again when they are done."
                    )
            elif action == "rerun":
                rs, queued = reruns.create_rerun(
                    session,
                    ctx.settings,
                    ctx.dispatcher,
                    found,
                    submission_ids=None,
                    name=None,
                    note="rerun from the organizer page",
                    actor=web.principal.actor,
                )
                text = (
                    f"Result set {rs.id} created with {len(queued)} evaluations queued; "
                    "promote it when they are done."
                )
            elif action == "publish":
                rs = reruns.publish(session, found, web.principal.actor)
                text = f"Published: participants now see the scores of result set {rs.id}."
            else:
                return _not_found(session, web, "such action")
    except ServiceError as error:
        return _done(request, back, "error", f"{what.get(action, 'Not done')}: {error.detail}.")
    return _done(request, back, kind, text)


@router.post("/organizer/submissions/{submission_id}/{action}")
def submission_action(
    request: Request,
    submission_id: DbId,
    action: str,
    csrf: Annotated[str, Form(max_length=200)] = "",
    reason: Annotated[str, Form(max_length=500)] = "",
    refund: Annotated[str, Form(max_length=10)] = "",
) -> Response:
    """An organizer's action on one submission, from its page: cancel its evaluation (with or
    without giving the upload back), disqualify it, or rerun it alone into a new result set."""
    ctx = _ctx(request)
    web = web_session.current(ctx, request)
    refused = _organizer_gate(request, web)
    if refused is not None:
        return refused
    assert web.principal is not None
    if _csrf_refused(request, web, csrf):
        with ctx.db.read() as session:
            return _message(session, web, 403, "Form expired", "Reload the page and try again.")
    back = urls.submission(submission_id)
    actor = web.principal.actor
    try:
        with ctx.db.write() as session:
            submission = submission_service.get_submission(session, submission_id)
            if action == "cancel":
                n = submission_service.cancel(
                    session, submission, refund=refund == "yes", actor=actor
                )
                text = (
                    f"Submission {submission_id} cancelled ({n} evaluation{'s' if n != 1 else ''} stopped)"
                    + ("; its upload was given back." if refund == "yes" else ".")
                )
            elif action == "disqualify":
                if not reason.strip():
                    raise ServiceError("say why (the team sees the reason)", code="reason_missing")
                submission_service.disqualify(session, submission, reason.strip(), actor)
                text = f"Submission {submission_id} is disqualified: it counts on no leaderboard."
            elif action == "rerun":
                rs, _ = reruns.create_rerun(
                    session,
                    ctx.settings,
                    ctx.dispatcher,
                    submission.phase,
                    submission_ids=[submission_id],
                    name=None,
                    note=f"rerun of submission {submission_id} from its page",
                    actor=actor,
                )
                track, phase = submission.phase.track.name, submission.phase.name
                return _done(
                    request,
                    urls.result_sets(submission.phase.track.competition.slug, track, phase),
                    "ok",
                    f"Result set {rs.id} created: submission {submission_id} is evaluated again "
                    "into it, the other results are copied; promote it when it is done.",
                )
            else:
                return _not_found(session, web, "such action")
    except ServiceError as error:
        return _done(request, back, "error", f"Not done: {error.detail}.")
    return _done(request, back, "ok", text)
