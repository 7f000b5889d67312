"""Leaderboard JSON per phase (public; hidden phases show no rows to participants)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.responses import Response
from sqlalchemy.orm import Session

from server.api.deps import Ctx, Viewer
from server.api.problems import ApiProblemError, responses
from server.api.schemas.leaderboards import Leaderboard, LeaderboardRow
from server.services import board_cache, leaderboards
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
            for r in leaderboards.board(session, phase, rs)
        ]
    board = Leaderboard(
        competition=phase.track.competition.slug,
        track=phase.track.name,
        phase=phase.name,
        phase_id=phase.id,
        result_set_id=rs.id,
        counting_rule=phase.counting_rule.value,
        hidden=not visible,
        active=leaderboards.active_count(session, rs.id),
        rows=rows,
    )
    return board.model_dump_json().encode()


@router.get("/phases/{phase_id}/leaderboard", response_model=Leaderboard, responses=responses(403))
def get_leaderboard(
    phase_id: int,
    ctx: Ctx,
    viewer: Viewer,
    result_set: Annotated[int | None, Query(description="organizers: another result set")] = None,
) -> Response:
    """Rank, team, score (full precision), per-kind and per-system columns, submission count and
    time of the counting submission, from the phase's official result set.

    Served from a per-process cache keyed by the phase's board generation, which every change
    to the board bumps in its own transaction: never stale."""
    organizer = viewer is not None and viewer.is_organizer
    if result_set is not None and not organizer:
        raise ApiProblemError(403, "organizer_only", "only organizers may view other result sets")
    with ctx.db.read() as session:
        current = board_cache.generation(session, phase_id)  # first: the board is at least this
        body = ctx.boards.get(
            (phase_id, result_set, organizer),
            current,
            lambda: _board(session, phase_id, result_set, organizer),
        )
    return Response(body, media_type="application/json")
