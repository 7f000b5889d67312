"""Builds the organizer pages: the queue and workers, recent failures by verdict, and a phase's
result sets with the diff between two of them (``server.services.reruns`` does the diffing)."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy.orm import Session

from leaderboard.formatting import precision_for
from leaderboard.organizer_page import (
    DiffLine,
    FailureCount,
    FailureLine,
    PhaseLink,
    ResultSetLine,
    ResultSetsPage,
    RunningLine,
    StatusPage,
    WaitingLine,
    WorkerLine,
)
from server.context import ServiceContext
from server.db.models import Competition, Phase
from server.services import queue_status, reruns
from server.services.errors import ServiceError
from server.web import queries
from server.web.board_view import label

FAILURE_WINDOW_DAYS = 7
#: A phase's visibility in words (``Visibility`` values).
VISIBILITY_WORDS = {
    "public": "public: scores show as soon as they are computed",
    "on_publish": "hidden until published: only organizers see scores before",
}


def status(
    ctx: ServiceContext, session: Session, now: datetime, comp: Competition | None = None
) -> StatusPage:
    """The server's queue, workers and failures, and every competition's phases; with ``comp``,
    the evaluations and phases of that competition only (the workers and counts stay the
    server's: they are shared)."""
    counts = queue_status.by_state(session)
    since = queries.since(now, FAILURE_WINDOW_DAYS)
    comps = [comp] if comp is not None else queries.competitions(session)
    only = comp.id if comp is not None else None
    links = []
    for phase in (p for c in comps for p in queries.phases(session, c.id)):
        rs = queries.official(session, phase.id)
        links.append(
            PhaseLink(
                phase.track.name,
                phase.name,
                label(phase.track.name, phase.name),
                phase.visibility.value,
                bool(rs and rs.published),
                VISIBILITY_WORDS.get(phase.visibility.value, phase.visibility.value),
                slug=phase.track.competition.slug,
                competition=phase.track.competition.title,
            )
        )
    return StatusPage(
        now=now,
        queued=counts.get("queued", 0),
        running_count=counts.get("running", 0),
        oldest_queued_at=queue_status.oldest_queued(session),
        running=tuple(
            RunningLine(
                evaluation_id=r.evaluation.id,
                submission_id=r.evaluation.submission_id,
                team=r.team,
                track=r.track,
                phase=r.phase,
                worker=r.evaluation.lease_owner or "—",
                started_at=r.evaluation.started_at,
                lease_expires_at=r.evaluation.lease_expires_at,
                done=r.evaluation.progress_done,
                total=r.evaluation.progress_total,
                attempts=r.evaluation.attempts,
                competition=r.competition,
            )
            for r in queries.running(session, competition_id=only)
        ),
        waiting=tuple(
            WaitingLine(
                r.evaluation.id,
                r.evaluation.submission_id,
                r.team,
                r.track,
                r.phase,
                r.evaluation.queued_at,
                r.evaluation.attempts,
                r.competition,
            )
            for r in queries.waiting(session, competition_id=only)
        ),
        workers=tuple(
            WorkerLine(
                name=w.record.id,
                host=w.record.host,
                heartbeat_at=w.record.heartbeat_at,
                current_evaluation_id=w.record.current_evaluation_id,
                evaluations_done=w.record.evaluations_done,
                alive=w.alive,
            )
            for w in queue_status.workers(session, ctx.settings, now)
        ),
        failure_counts=tuple(
            FailureCount(v, n, last)
            for v, n, last in queries.failure_counts(session, since, competition_id=only)
        ),
        failures=tuple(
            FailureLine(
                r.evaluation.id,
                r.evaluation.submission_id,
                r.team,
                r.track,
                r.phase,
                r.evaluation.verdict or "—",
                r.evaluation.message or "",
                r.evaluation.finished_at,
                r.competition,
            )
            for r in queries.recent_failures(session, since, competition_id=only)
        ),
        phases=tuple(links),
        version=queries.status_version(session),
        competition=comp.title if comp is not None else "",
        slug=comp.slug if comp is not None else "",
        several=comp is None and len(comps) > 1,
    )


def result_sets(
    session: Session, phase: Phase, *, diff_from: int | None, diff_to: int | None
) -> ResultSetsPage:
    sets = reruns.result_sets(session, phase.id)
    lines = []
    for rs in reversed(sets):
        counts = reruns.counts(session, rs.id)
        lines.append(
            ResultSetLine(
                id=rs.id,
                name=rs.name,
                created_at=rs.created_at,
                official=rs.official,
                published=rs.published,
                evaluations=sum(counts.values()),
                finished=counts.get("done", 0),
                note=rs.note,
            )
        )
    official = next((rs for rs in sets if rs.official), None)
    by_id = {rs.id: rs for rs in sets}
    if diff_from is None and diff_to is None and len(sets) >= 2:
        # by default, the official set against the newest other one: two different sets
        base = official or sets[-2]
        diff_from = base.id
        diff_to = next(rs.id for rs in reversed(sets) if rs.id != base.id)
    elif diff_from is None or diff_to is None:
        diff_from = diff_to = None
    diff: tuple[DiffLine, ...] | None = None
    error = ""
    if diff_from is not None and diff_to is not None:
        before, after = by_id.get(diff_from), by_id.get(diff_to)
        if before is None or after is None:
            error = "Both result sets must belong to this phase."
        else:
            try:
                ranks, _, pending = reruns.diff(session, phase, before, after)
            except ServiceError as exc:
                error = exc.detail
            else:
                diff = tuple(
                    DiffLine(c.team, c.rank_before, c.rank_after, c.score_before, c.score_after)
                    for c in ranks
                )
                if pending:
                    error = (
                        f"{pending} evaluations are not finished yet; the diff may still change."
                    )
                lacking = reruns.missing(session, after)
                if lacking:
                    error = (
                        f"{error} {reruns.lacking_text(lacking, after.id)} (uploaded after it "
                        "finished): promoting it queues them first."
                    ).strip()
    return ResultSetsPage(
        track=phase.track.name,
        phase=phase.name,
        title=label(phase.track.name, phase.name),
        visibility=phase.visibility.value,
        visibility_text=VISIBILITY_WORDS.get(phase.visibility.value, phase.visibility.value),
        published=bool(official and official.published),
        precision=precision_for(phase.track.name),
        sets=tuple(lines),
        diff_from=diff_from,
        diff_to=diff_to,
        diff=diff,
        diff_error=error,
        slug=phase.track.competition.slug,
        competition=phase.track.competition.title,
    )
