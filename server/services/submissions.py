"""The accept path of an upload, and organizer/participant actions on submissions.

Accepting is split so the database write lock is held as briefly as possible:

1. :func:`prepare` (no writes): phase open, size, cheap validation, quota pre-check, notices,
   the sha256 of the bytes;
2. :func:`accept` in ONE write transaction: quota check-and-reserve, the bytes (content-addressed,
   in the database), the ``Submission`` row, the ``Evaluation`` row (``queued``) in the phase's
   official result set, the audit event; dispatch happens only after that transaction commits.

A bad upload fails in step 1: nothing stored, no quota spent. A quota race lost in step 2 rolls
back everything, bytes included.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from server.context import ServiceContext
from server.db.base import utcnow
from server.db.engine import rowcount
from server.db.hooks import after_commit
from server.db.models import (
    ACTIVE_STATES,
    Evaluation,
    EvaluationState,
    Phase,
    Submission,
    WorkerRecord,
)
from server.evaluation.validate import check_upload
from server.evaluation.versions import evaluator_version
from server.queue.deadlines import dispatch_deadline
from server.services import audit, quota
from server.services.audit import Actor
from server.services.errors import (
    ConflictError,
    ForbiddenError,
    InvalidUploadError,
    NotFoundError,
    PayloadTooLargeError,
    QuotaExceededError,
)
from server.services.phases import check_open
from server.services.visibility import official_result_set
from server.storage import db_blobs
from simulators.errors import SubmissionError


@dataclass(frozen=True)
class PreparedUpload:
    phase_id: int
    track: str
    team_id: int
    user_id: int
    filename: str
    data: bytes
    sha256: str
    info: dict[str, Any]
    warnings: list[dict[str, Any]]
    notices: list[str] = field(default_factory=list)


def robo_notices(session: Session, ctx: ServiceContext, now: datetime) -> list[str]:
    """What a ROBO uploader must know about how (or whether) its controller will run."""
    alive_after = now - timedelta(
        seconds=max(3 * ctx.settings.heartbeat_seconds, ctx.settings.lease_seconds)
    )
    caps = session.scalars(
        select(WorkerRecord.capabilities).where(
            WorkerRecord.stopped_at.is_(None), WorkerRecord.heartbeat_at >= alive_after
        )
    ).all()
    runners = {c.get("robo_runner") for c in caps}
    if "docker" in runners:
        return []
    if "local" in runners:
        return [
            "no Docker engine: this controller will run WITHOUT isolation, as a plain process "
            "(the organizer allowed the local runner)"
        ]
    problems = sorted({str(c.get("robo_problem")) for c in caps if c.get("robo_problem")})
    why = f" ({problems[0]})" if problems else ""
    return [
        "no worker with an isolated runner (Docker) is available: this submission waits in the "
        f"queue until one is; it never runs unisolated{why}"
    ]


def prepare(
    session: Session,
    ctx: ServiceContext,
    phase: Phase,
    *,
    user_id: int,
    team_id: int | None,
    filename: str,
    data: bytes,
    now: datetime,
) -> PreparedUpload:
    """Every check that needs no write; raises a ServiceError (nothing is stored or charged)."""
    if team_id is None:
        raise ForbiddenError("only members of a team can submit", code="no_team")
    check_open(phase, now)
    limit = min(
        int(phase.limits.get("max_upload_bytes", ctx.settings.max_upload_bytes)),
        ctx.settings.max_upload_bytes,
    )
    if len(data) > limit:
        raise PayloadTooLargeError(
            f"the upload has {len(data)} bytes; this phase accepts at most {limit}",
            max_bytes=limit,
            size=len(data),
        )
    if not data:
        raise InvalidUploadError(
            "the upload is empty", code="empty_upload", location={"file": filename}
        )
    competition = phase.track.competition
    bundle = ctx.bundle(competition.bundle_path, competition.bundle_checksum)
    try:
        check = check_upload(phase.track.name, bundle, data, filename=filename, max_bytes=limit)
    except SubmissionError as exc:
        extra = {"rule": exc.rule, "location": exc.location.as_dict()}
        if exc.details:
            extra["details"] = exc.details
        raise InvalidUploadError(exc.message, code=exc.rule, **extra) from exc
    current = quota.state(session, phase, team_id)
    if current.remaining is not None and current.remaining <= 0:
        raise QuotaExceededError(
            f"the team has used all {current.limit} uploads of this phase",
            quota=phase.quota,
            granted=current.granted,
            used=current.used,
        )
    notices = robo_notices(session, ctx, now) if phase.track.name == "robo" else []
    return PreparedUpload(
        phase_id=phase.id,
        track=phase.track.name,
        team_id=team_id,
        user_id=user_id,
        filename=filename,
        data=data,
        sha256=db_blobs.digest(data),
        info=check.info,
        warnings=check.warnings,
        notices=notices,
    )


def accept(
    session: Session, ctx: ServiceContext, upload: PreparedUpload, actor: Actor
) -> Submission:
    """Reserve quota and create the submission and its queued evaluation (one transaction)."""
    now = utcnow()
    phase = session.get(Phase, upload.phase_id)
    if phase is None:
        raise NotFoundError(f"no phase {upload.phase_id}", code="phase_not_found")
    charged = quota.reserve(session, phase, upload.team_id)
    sha256 = upload.sha256
    db_blobs.store(session, sha256, upload.data)
    submission = Submission(
        phase_id=phase.id,
        team_id=upload.team_id,
        user_id=upload.user_id,
        filename=upload.filename,
        sha256=sha256,
        size=len(upload.data),
        created_at=now,
        charged=True,
        upload_info={**upload.info, "warnings": upload.warnings, "notices": upload.notices},
    )
    session.add(submission)
    session.flush()
    result_set = official_result_set(session, phase.id)
    evaluation = Evaluation(
        submission_id=submission.id,
        phase_id=phase.id,
        result_set_id=result_set.id,
        evaluator_version=evaluator_version(upload.track),
        track=upload.track,
        state=EvaluationState.QUEUED,
        queued_at=now,
        deadline_at=dispatch_deadline(ctx.settings, now),
    )
    session.add(evaluation)
    session.flush()
    audit.record(
        session,
        actor,
        "submission.accepted",
        f"submission:{submission.id}",
        phase_id=phase.id,
        sha256=sha256,
        size=submission.size,
        evaluation_id=evaluation.id,
        quota_used=charged.used,
    )
    eid = evaluation.id
    track = upload.track
    after_commit(session, lambda: ctx.dispatcher.dispatch([eid], track))
    return submission


def get_submission(session: Session, submission_id: int) -> Submission:
    submission = session.get(Submission, submission_id)
    if submission is None:
        raise NotFoundError(f"no submission {submission_id}", code="submission_not_found")
    return submission


def cancel(session: Session, submission: Submission, *, refund: bool, actor: Actor) -> int:
    """Cancel every queued or running evaluation of the submission; returns how many."""
    now = utcnow()
    if submission.cancelled_at is not None:
        raise ConflictError("the submission is already cancelled", code="already_cancelled")
    result = session.execute(
        update(Evaluation)
        .where(Evaluation.submission_id == submission.id, Evaluation.state.in_(ACTIVE_STATES))
        .values(
            state=EvaluationState.CANCELLED,
            finished_at=now,
            lease_token=None,
            lease_expires_at=None,
            deadline_at=None,
        )
    )
    submission.cancelled_at = now
    refunded = False
    if refund and submission.charged:
        submission.charged = False
        quota.refund(session, submission.phase_id, submission.team_id)
        refunded = True
    cancelled = rowcount(result)
    audit.record(
        session,
        actor,
        "submission.cancelled",
        f"submission:{submission.id}",
        evaluations_cancelled=cancelled,
        refunded=refunded,
    )
    return cancelled


def disqualify(session: Session, submission: Submission, reason: str, actor: Actor) -> None:
    if submission.disqualified_at is not None:
        raise ConflictError("the submission is already disqualified", code="already_disqualified")
    submission.disqualified_at = utcnow()
    submission.disqualified_reason = reason
    audit.record(
        session, actor, "submission.disqualified", f"submission:{submission.id}", reason=reason
    )


def select_for_ranking(session: Session, submission: Submission, actor: Actor) -> None:
    """Mark the one submission of the team that counts under the ``selected`` rule."""
    if submission.cancelled_at is not None:
        raise ConflictError(
            "a cancelled submission cannot be selected", code="submission_cancelled"
        )
    session.execute(
        update(Submission)
        .where(
            Submission.phase_id == submission.phase_id,
            Submission.team_id == submission.team_id,
            Submission.id != submission.id,
        )
        .values(selected=False)
    )
    submission.selected = True
    audit.record(session, actor, "submission.selected", f"submission:{submission.id}")
