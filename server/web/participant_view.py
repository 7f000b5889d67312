"""Builds the participant page: where the team stands in each phase (open, quota used, next slot),
its submissions with scores only where visible, the downloads, and a refused upload's problem."""

from __future__ import annotations

from datetime import datetime
from http import HTTPStatus
from typing import Any

from sqlalchemy.orm import Session

from leaderboard.formatting import precision_for, timestamp
from leaderboard.participant_page import Download, MePage, MySubmission, PhaseSlot, Problem
from sandbox.verdicts import Verdict
from server import filenames
from server.api.deps import Principal
from server.context import ServiceContext
from server.db.models import Phase
from server.services import downloads, quota
from server.services.errors import ServiceError
from server.services.phases import is_open
from server.services.visibility import scores_visible
from server.web import queries, submission_view
from server.web.board_view import label
from server.web.submission_view import where_text

UPLOAD_KIND = {
    "chem": (".csv,.zip,text/csv,application/zip", "a CHEM control CSV, or a zip holding one"),
    "robo": (".zip,.py,application/zip", "a ROBO zip or controller.py"),
}


def next_slot(phase: Phase, used: int, limit: int | None, now: datetime) -> str:
    """When the team can upload again, in words (quotas are per phase, not per day)."""
    if phase.opens_at is not None and now < phase.opens_at:
        return f"when the phase opens ({timestamp(phase.opens_at)})"
    if phase.closes_at is not None and now >= phase.closes_at:
        return "never: the phase is closed"
    if limit is None or used < limit:
        return "now"
    return (
        "none left in this phase: a slot comes back when an evaluation fails on our side "
        "(platform error) or an organizer grants more"
    )


def slots(session: Session, team_id: int | None, now: datetime) -> tuple[PhaseSlot, ...]:
    comp = queries.competition(session)
    if comp is None:
        return ()
    out = []
    for phase in queries.phases(session, comp.id):
        track = phase.track.name
        state = quota.state(session, phase, team_id) if team_id is not None else None
        used = state.used if state else 0
        limit = state.limit if state else phase.quota
        accept, hint = UPLOAD_KIND.get(track, ("", "a file"))
        out.append(
            PhaseSlot(
                track=track,
                phase=phase.name,
                label=label(track, phase.name),
                is_open=is_open(phase, now) and team_id is not None,
                opens_at=phase.opens_at,
                closes_at=phase.closes_at,
                used=used,
                limit=limit,
                accept=accept,
                hint=hint,
                next_slot=next_slot(phase, used, limit, now)
                if team_id is not None
                else "only team members can upload",
            )
        )
    return tuple(out)


def my_submissions(session: Session, team_id: int | None) -> tuple[MySubmission, ...]:
    if team_id is None:
        return ()
    out = []
    visible: dict[int, bool] = {}
    for row in queries.team_submissions(session, team_id):
        s, e = row.submission, row.evaluation
        if s.phase_id not in visible:
            visible[s.phase_id] = scores_visible(
                s.phase, queries.official(session, s.phase_id), organizer=False
            )
        state = submission_view.state_of(s, e)
        verdict = e.verdict if e is not None else None
        shown = visible[s.phase_id]
        out.append(
            MySubmission(
                id=s.id,
                track=row.track,
                phase=s.phase.name,
                filename=filenames.shown(s.filename),
                created_at=s.created_at,
                state=state,
                verdict=verdict,
                score=(
                    e.score if shown and e is not None and verdict == Verdict.SCORED.value else None
                ),
                score_hidden=not shown and verdict is not None,
                precision=precision_for(row.track),
            )
        )
    return tuple(out)


def download_list(ctx: ServiceContext, session: Session) -> tuple[Download, ...]:
    comp = queries.competition(session)
    if comp is None:
        return ()
    root = ctx.bundle(comp.bundle_path, comp.bundle_checksum).root
    out = []
    for track in comp.tracks:
        for d in downloads.available(root, track.name):
            out.append(
                Download(
                    track=track.name,
                    name=d.name,
                    label=d.description,
                    url=f"/api/v1/competitions/{comp.slug}/tracks/{track.name}/downloads/{d.name}",
                    size=downloads.size_of(root, comp.bundle_checksum, d, ctx.downloads_dir),
                )
            )
    return tuple(out)


def problem_of(error: ServiceError, track: str, phase: str) -> Problem:
    """The API's problem for a refused upload, as the page shows it (same code, same detail)."""
    extra: dict[str, Any] = error.extra
    location = extra.get("location")
    return Problem(
        title=HTTPStatus(error.status).phrase,
        detail=error.detail,
        code=error.code,
        status=error.status,
        where=where_text(location) if isinstance(location, dict) else "",
        track=track,
        phase=phase,
    )


def build(
    ctx: ServiceContext,
    session: Session,
    principal: Principal,
    now: datetime,
    *,
    problem: Problem | None = None,
    accepted: int | None = None,
) -> MePage:
    return MePage(
        name=principal.name,
        team=principal.team,
        now=now,
        slots=slots(session, principal.team_id, now),
        submissions=my_submissions(session, principal.team_id),
        downloads=download_list(ctx, session),
        problem=problem,
        accepted=accepted,
    )


def version(page: MePage) -> str:
    return ";".join(f"{s.id}:{s.state}:{s.verdict}" for s in page.submissions)
