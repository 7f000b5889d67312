"""Leaderboard JSON per phase (public; hidden phases show no rows to participants)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from server.api.deps import Ctx, Viewer
from server.api.params import DbId
from server.api.problems import ApiProblemError, responses
from server.api.schemas.leaderboards import Leaderboard, LeaderboardRow
from server.boards import computation
from server.context import ServiceContext
from server.services import phases as phase_service
from server.services.reruns import get_result_set
from server.services.visibility import official_result_set, scores_visible

router = APIRouter(prefix="/api/v1", tags=["leaderboards"], responses=responses(404))


def _board(session: Session, phase_id: int, result_set: int | None, organizer: bool) -> bytes:
    phase = phase_service.get_phase(session, phase_id)
    if result_set is not None:
        rs = get_result_set(session, result_set)
        if rs.phase_id != phase.id:
            raise ApiProblemError(
                404, "result_set_not_found", "that result set belongs to another phase"
            )
    else:
        rs = official_result_set(session, phase.id)
    visible = scores_visible(phase, rs, organizer=organizer)
    rows = []
    if visible:
        rows = [
            LeaderboardRow(
                rank=r.ranked.rank,
                team=r.ranked.team,
                score=r.ranked.score,
                submission_id=r.ranked.entry.submission_id,
                submitted_at=r.ranked.entry.submitted_at,
                submission_count=r.ranked.submission_count,
                kinds=r.kinds,
                systems=r.systems,
            )
            for r in computation.board(session, phase, rs)
        ]
    board = Leaderboard(
        competition=phase.track.competition.slug,
        track=phase.track.name,
        phase=phase.name,
        phase_id=phase.id,
        result_set_id=rs.id,
        counting_rule=phase.counting_rule.value,
        hidden=not visible,
        active=computation.active_count(session, rs.id) if visible else None,
        rows=rows,
    )
    return board.model_dump_json().encode()


def _build(ctx: ServiceContext, phase_id: int, result_set: int | None, organizer: bool) -> bytes:
    with ctx.db.read() as session:
        return _board(session, phase_id, result_set, organizer)


@router.get("/phases/{phase_id}/leaderboard", response_model=Leaderboard, responses=responses(403))
async def get_leaderboard(
    phase_id: DbId,
    request: Request,
    ctx: Ctx,
    viewer: Viewer,
    result_set: Annotated[DbId | None, Query(description="organizers: another result set")] = None,
) -> Response:
    """Rank, team, score (full precision), per-kind and per-system columns, submission count and
    time of the counting submission, from the phase's official result set.

    Served from a per-process cache keyed by the phase's board generation, which every change
    to the board bumps in its own transaction: never stale. gzip when accepted; an ETag for
    conditional requests (``If-None-Match`` -> 304).

    The route is async: a cached board costs one primary-key read on the event loop's own
    connection (cheaper than a hop to the thread pool; on PostgreSQL an awaited read shared by
    the requests that arrived while the previous one was in flight, see
    :mod:`server.boards.generation_reads`); computing a board runs in the pool."""
    organizer = viewer is not None and viewer.is_organizer
    if result_set is not None and not organizer:
        raise ApiProblemError(403, "organizer_only", "only organizers may view other result sets")
    key = (phase_id, result_set, organizer)
    current = await ctx.generations.read(phase_id)  # first: what is served reflects at least this
    entry = ctx.boards.cached(key, current)
    if entry is None:
        entry = await run_in_threadpool(
            ctx.boards.get, key, current, lambda: _build(ctx, phase_id, result_set, organizer)
        )
    headers = {"ETag": entry.etag, "Vary": "Accept-Encoding, Authorization"}
    if request.headers.get("if-none-match") == entry.etag:
        return Response(status_code=304, headers=headers)
    if "gzip" in request.headers.get("accept-encoding", "") and len(entry.body) > 1024:
        headers["Content-Encoding"] = "gzip"
        return Response(entry.gzipped(), media_type="application/json", headers=headers)
    return Response(entry.body, media_type="application/json", headers=headers)
