"""Organizer operations: queue and workers, audit log, quota grants, reruns, result sets,
diffs, promotion and publication. Every change is recorded in the audit log."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, status
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.api.deps import Ctx, Organizer
from server.api.params import DbId
from server.api.problems import ApiProblemError, responses
from server.api.schemas.leaderboards import (
    RankChange,
    RerunIn,
    ResultSetDiff,
    ResultSetOut,
    SubmissionChange,
)
from server.api.schemas.organizer import (
    AuditOut,
    QueueStatus,
    QuotaGrantIn,
    QuotaOut,
    RunningOut,
    WorkerOut,
)
from server.api.serializers import result_set_out
from server.db.base import utcnow
from server.db.models import AuditEvent, Team
from server.services import audit, queue_status, quota, reruns
from server.services import phases as phase_service
from server.services.visibility import official_result_set

router = APIRouter(prefix="/api/v1", tags=["organizer"], responses=responses(401, 403, 404))


def _workers(session: Session, ctx: Ctx) -> list[WorkerOut]:
    now = utcnow()
    return [
        WorkerOut(
            id=v.record.id,
            host=v.record.host,
            pid=v.record.pid,
            started_at=v.record.started_at,
            heartbeat_at=v.record.heartbeat_at,
            heartbeat_age_s=v.age_s,
            alive=v.alive,
            stopped_at=v.record.stopped_at,
            capabilities=v.record.capabilities,
            current_evaluation_id=v.record.current_evaluation_id,
            evaluations_done=v.record.evaluations_done,
        )
        for v in queue_status.workers(session, ctx.settings, now)
    ]


@router.get("/admin/queue", response_model=QueueStatus)
def get_queue(ctx: Ctx, _: Organizer) -> QueueStatus:
    """Queue depth, evaluations by state and track, the oldest waiting row, running jobs, workers."""
    with ctx.db.read() as session:
        now = utcnow()
        states = queue_status.by_state(session)
        oldest = queue_status.oldest_queued(session)
        views = queue_status.workers(session, ctx.settings, now)
        return QueueStatus(
            depth=states.get("queued", 0),
            by_state=states,
            by_track=queue_status.by_track_state(session),
            oldest_queued_age_s=(now - oldest).total_seconds() if oldest else None,
            running=[
                RunningOut(
                    evaluation_id=e.id,
                    submission_id=e.submission_id,
                    track=e.track,
                    phase_id=e.phase_id,
                    worker=e.lease_owner,
                    progress_done=e.progress_done,
                    progress_total=e.progress_total,
                    started_at=e.started_at,
                    lease_expires_at=e.lease_expires_at,
                )
                for e in queue_status.running(session)
            ],
            workers=_workers(session, ctx),
            robo_isolation=queue_status.robo_isolation(views),
        )


@router.get("/admin/workers", response_model=list[WorkerOut])
def get_workers(ctx: Ctx, _: Organizer) -> list[WorkerOut]:
    with ctx.db.read() as session:
        return _workers(session, ctx)


@router.get("/admin/audit", response_model=list[AuditOut])
def get_audit(
    ctx: Ctx,
    _: Organizer,
    action: Annotated[
        str | None, Query(description="only this action, e.g. phase.published")
    ] = None,
    subject: Annotated[
        str | None, Query(description="only this subject, e.g. submission:3")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 200,
    before_id: Annotated[DbId | None, Query()] = None,
) -> list[AuditOut]:
    """The audit log, newest first."""
    query = select(AuditEvent).order_by(AuditEvent.id.desc()).limit(limit)
    if action:
        query = query.where(AuditEvent.action == action)
    if subject:
        query = query.where(AuditEvent.subject == subject)
    if before_id:
        query = query.where(AuditEvent.id < before_id)
    with ctx.db.read() as session:
        return [
            AuditOut(
                id=e.id,
                at=e.at,
                actor=e.actor,
                action=e.action,
                subject=e.subject,
                details=e.details,
            )
            for e in session.scalars(query)
        ]


@router.post("/phases/{phase_id}/quota-grants", response_model=QuotaOut, responses=responses(422))
def grant_quota(phase_id: DbId, body: QuotaGrantIn, ctx: Ctx, organizer: Organizer) -> QuotaOut:
    """Give a team extra uploads in a phase."""
    with ctx.db.write() as session:
        phase = phase_service.get_phase(session, phase_id)
        team = session.scalar(select(Team).where(Team.name == body.team))
        if team is None:
            raise ApiProblemError(404, "team_not_found", f"no team {body.team!r}")
        state = quota.grant(session, phase, team.id, body.extra)
        audit.record(
            session,
            organizer.actor,
            "quota.granted",
            f"phase:{phase.id}",
            team=team.name,
            extra=body.extra,
        )
        return QuotaOut(
            phase_id=phase.id,
            team=team.name,
            quota=state.quota,
            granted=state.granted,
            used=state.used,
            remaining=state.remaining,
        )


@router.get("/phases/{phase_id}/result-sets", response_model=list[ResultSetOut])
def list_result_sets(phase_id: DbId, ctx: Ctx, _: Organizer) -> list[ResultSetOut]:
    with ctx.db.read() as session:
        phase_service.get_phase(session, phase_id)
        return [result_set_out(session, rs) for rs in reruns.result_sets(session, phase_id)]


@router.post(
    "/phases/{phase_id}/reruns",
    response_model=ResultSetOut,
    status_code=status.HTTP_201_CREATED,
    responses=responses(422),
)
def rerun(phase_id: DbId, body: RerunIn, ctx: Ctx, organizer: Organizer) -> ResultSetOut:
    """Evaluate the phase's submissions (or the chosen ones) again into a new result set.

    The official result set is not touched; promote the new one once its diff looks right.
    """
    with ctx.db.write() as session:
        phase = phase_service.get_phase(session, phase_id)
        rs, _ = reruns.create_rerun(
            session,
            ctx.settings,
            ctx.dispatcher,
            phase,
            submission_ids=body.submissions,
            name=body.name,
            note=body.note,
            actor=organizer.actor,
        )
        session.flush()
        return result_set_out(session, rs)


@router.get("/result-sets/{result_set_id}", response_model=ResultSetOut)
def get_result_set(result_set_id: DbId, ctx: Ctx, _: Organizer) -> ResultSetOut:
    with ctx.db.read() as session:
        return result_set_out(session, reruns.get_result_set(session, result_set_id))


@router.get(
    "/result-sets/{result_set_id}/diff", response_model=ResultSetDiff, responses=responses(409)
)
def diff(
    result_set_id: DbId,
    ctx: Ctx,
    _: Organizer,
    against: Annotated[
        DbId | None, Query(description="default: the phase's official result set")
    ] = None,
) -> ResultSetDiff:
    """Rank and score changes between ``against`` (before) and this result set (after)."""
    with ctx.db.read() as session:
        after = reruns.get_result_set(session, result_set_id)
        phase = phase_service.get_phase(session, after.phase_id)
        if against is None:
            before = official_result_set(session, phase.id)
        else:
            before = reruns.get_result_set(session, against)
        ranks, submissions, pending = reruns.diff(session, phase, before, after)
        return ResultSetDiff(
            before=before.id,
            after=after.id,
            ranks=[RankChange(**vars(r)) for r in ranks],
            submissions=[SubmissionChange(**vars(s)) for s in submissions],
            pending=pending,
            joined=reruns.joined(session, after),
            missing=reruns.missing(session, after),
        )


@router.post(
    "/result-sets/{result_set_id}/promote", response_model=ResultSetOut, responses=responses(409)
)
def promote(result_set_id: DbId, ctx: Ctx, organizer: Organizer) -> ResultSetOut:
    """Make this result set the phase's official one (what the leaderboard shows).

    It must hold every active submission of the phase, all finished: unfinished evaluations are
    a 409 ``result_set_incomplete``; submissions it lacks (uploaded after the rerun finished)
    are queued into it and answered with the same 409 naming them in ``missing``: promote it
    again once they are evaluated. If the phase's results were published, the promoted set is
    published too; if not, it is not."""
    with ctx.db.write() as session:
        done = reruns.promote(
            session,
            ctx.settings,
            ctx.dispatcher,
            reruns.get_result_set(session, result_set_id),
            organizer.actor,
        )
        if done.promoted:
            return result_set_out(session, done.result_set)
    # committed: the evaluations of the missing submissions are queued
    raise ApiProblemError(
        409,
        "result_set_incomplete",
        f"{reruns.lacking_text(done.missing, result_set_id)}; queued into it now: promote it "
        "again when they are done",
        missing=done.missing,
    )


@router.post("/phases/{phase_id}/publish", response_model=ResultSetOut)
def publish(
    phase_id: DbId,
    ctx: Ctx,
    organizer: Organizer,
    published: Annotated[bool, Query(description="false withdraws publication")] = True,
) -> ResultSetOut:
    """Publish (or withdraw) the official results of a phase: participants then see its scores."""
    with ctx.db.write() as session:
        phase = phase_service.get_phase(session, phase_id)
        return result_set_out(
            session, reruns.publish(session, phase, organizer.actor, published=published)
        )
