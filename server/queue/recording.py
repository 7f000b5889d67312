"""Recording an outcome: once per evaluation, in one transaction, only by the lease holder.

The state change is a conditional UPDATE on (id, lease token, running): a worker whose lease was
taken away (expired and requeued, cancelled) updates nothing, and its late result is discarded.
A ``platform_error`` is the platform's fault: it goes back to the queue while attempts remain,
otherwise it is final and the upload's quota is refunded.
"""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from sandbox.verdicts import Verdict
from server.boards import invalidation
from server.db.engine import rowcount
from server.db.models import (
    Evaluation,
    EvaluationState,
    ItemResult,
    PlotImage,
    Submission,
    SystemResult,
)
from server.queue.deadlines import dispatch_deadline
from server.queue.leases import Claim
from server.services import audit, quota
from server.services.audit import Actor
from server.services.jsonsafe import json_safe
from server.settings import Settings


class Recorded(StrEnum):
    RECORDED = "recorded"
    REQUEUED = "requeued"
    DISCARDED = "discarded"


def _finite(value: float | None) -> float | None:
    return None if value is None else float(value)


def refund_if_charged(session: Session, evaluation: Evaluation) -> bool:
    """Refund the upload's quota for a platform failure of its first (charging) evaluation."""
    if evaluation.rerun:
        return False
    submission = session.get(Submission, evaluation.submission_id, with_for_update=True)
    if submission is None or not submission.charged:
        return False
    submission.charged = False
    quota.refund(session, submission.phase_id, submission.team_id)
    return True


def record(
    session: Session,
    settings: Settings,
    lease: Claim,
    outcome: Any,
    *,
    now: datetime,
    progress: tuple[int, int] | None = None,
) -> Recorded:
    """Store ``outcome`` (a :class:`server.evaluation.outcome.Outcome`) for ``lease``."""
    owned = (
        Evaluation.id == lease.evaluation_id,
        Evaluation.lease_token == lease.token,
        Evaluation.state == EvaluationState.RUNNING,
    )
    actor = Actor.worker(lease.worker_id)
    subject = f"evaluation:{lease.evaluation_id}"
    verdict = Verdict(outcome.verdict)
    retry = verdict.is_platform_fault and lease.attempt < settings.max_attempts
    if retry:
        result = session.execute(
            update(Evaluation)
            .where(*owned)
            .values(
                state=EvaluationState.QUEUED,
                lease_owner=None,
                lease_token=None,
                lease_expires_at=None,
                queued_at=now,
                deadline_at=dispatch_deadline(settings, now),
                progress_done=0,
                message=outcome.message,
            )
        )
        if rowcount(result) != 1:
            audit.record(session, actor, "evaluation.late_result_discarded", subject)
            return Recorded.DISCARDED
        audit.record(
            session,
            actor,
            "evaluation.requeued",
            subject,
            why="platform_error",
            attempt=lease.attempt,
            message=outcome.message,
        )
        return Recorded.REQUEUED

    provenance = {**outcome.provenance, "worker_id": lease.worker_id, "attempt": lease.attempt}
    phase_id = session.execute(
        update(Evaluation)
        .where(*owned)
        .values(
            state=EvaluationState.DONE,
            verdict=verdict.value,
            score=_finite(outcome.score),
            message=outcome.message,
            location=json_safe(outcome.location),
            summary=json_safe(outcome.summary),
            warnings=json_safe(list(outcome.warnings)),
            log_tail=outcome.log_tail,
            provenance=json_safe(provenance),
            finished_at=now,
            lease_token=None,
            lease_expires_at=None,
            deadline_at=None,
            **(
                {"progress_done": progress[0], "progress_total": progress[1]}
                if progress is not None
                else {"progress_done": Evaluation.progress_total}
            ),
        )
        .returning(Evaluation.phase_id)
    ).scalar_one_or_none()
    if phase_id is None:
        audit.record(session, actor, "evaluation.late_result_discarded", subject)
        return Recorded.DISCARDED
    invalidation.changed(session, phase_id)  # a Core update
    session.add_all(
        SystemResult(
            evaluation_id=lease.evaluation_id,
            system=s.system,
            kind=s.kind,
            score=_finite(s.score),
            terms=json_safe(s.terms),
        )
        for s in outcome.systems
    )
    session.add_all(
        ItemResult(
            evaluation_id=lease.evaluation_id,
            item=i.item,
            system=i.system,
            score=_finite(i.score),
            terms=json_safe(i.terms),
            series=i.series,
        )
        for i in outcome.items
    )
    session.add_all(  # the page's plots, rendered by the worker (server.plots.stored)
        PlotImage(
            evaluation_id=lease.evaluation_id,
            kind=p.kind,
            item=p.item,
            fmt=p.fmt,
            version=p.version,
            data=p.data,
        )
        for p in getattr(outcome, "plots", ())
    )
    refunded = False
    if verdict.is_platform_fault:
        evaluation = session.scalars(
            select(Evaluation).where(Evaluation.id == lease.evaluation_id)
        ).one()
        refunded = refund_if_charged(session, evaluation)
    audit.record(
        session,
        actor,
        "evaluation.finished",
        subject,
        verdict=verdict.value,
        score=outcome.score,
        attempt=lease.attempt,
        refunded=refunded,
    )
    return Recorded.RECORDED
