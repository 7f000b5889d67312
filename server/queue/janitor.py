"""The janitor: repairs what crashes and lost messages leave behind, so nothing stays stuck.

One sweep, in one transaction:

* ``running`` rows whose lease expired (the worker died or hangs) or whose run deadline passed:
  back to ``queued`` while attempts remain, else ``done`` with ``platform_error`` /
  ``worker_lost`` and the quota refunded;
* ``queued`` rows past their dispatch deadline (every queued row when ``redispatch_all``: the
  broker restarted and lost its messages): dispatched again, or, once queued longer than
  ``queue_timeout_seconds``, ``platform_error`` / ``no_worker`` with the quota refunded.

Dispatching happens after the sweep's transaction commits, grouped by track.

Rows are locked ``FOR UPDATE SKIP LOCKED`` (PostgreSQL), so several janitors can run safely.

:func:`take_back` does the same for the evaluations of one worker known to be dead (the embedded
executor saw its process exit): no need to wait for their leases to lapse.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from datetime import datetime, timedelta

from sqlalchemy import or_, select, update
from sqlalchemy.orm import Session

from sandbox.verdicts import Verdict
from server.db.hooks import after_commit
from server.db.models import Evaluation, EvaluationState, WorkerRecord
from server.queue.deadlines import dispatch_deadline
from server.queue.dispatch import Dispatcher
from server.queue.recording import refund_if_charged
from server.services import audit
from server.services.audit import SYSTEM
from server.settings import Settings


@dataclass
class SweepReport:
    requeued: list[int] = field(default_factory=list)
    failed: list[int] = field(default_factory=list)
    redispatched: list[int] = field(default_factory=list)

    @property
    def changed(self) -> bool:
        return bool(self.requeued or self.failed or self.redispatched)


def _fail(session: Session, evaluation: Evaluation, code: str, message: str, now: datetime) -> None:
    evaluation.state = EvaluationState.DONE
    evaluation.verdict = Verdict.PLATFORM_ERROR.value
    evaluation.message = f"{code}: {message}"
    evaluation.location = {}
    evaluation.finished_at = now
    evaluation.lease_token = None
    evaluation.lease_expires_at = None
    evaluation.deadline_at = None
    refunded = refund_if_charged(session, evaluation)
    audit.record(
        session,
        SYSTEM,
        "evaluation.failed",
        f"evaluation:{evaluation.id}",
        code=code,
        message=message,
        attempts=evaluation.attempts,
        refunded=refunded,
    )


def _requeue_or_fail(
    session: Session,
    settings: Settings,
    evaluation: Evaluation,
    why: str,
    now: datetime,
    report: SweepReport,
    tracks: dict[str, list[int]],
    **details: object,
) -> None:
    """A running evaluation whose claim is lost: back to the queue while attempts remain (the
    lost attempt counts), else ``platform_error`` / ``worker_lost``, refunded."""
    owner = evaluation.lease_owner
    if evaluation.attempts >= settings.max_attempts:
        _fail(
            session,
            evaluation,
            "worker_lost",
            f"{why} on {owner} after {evaluation.attempts} attempts",
            now,
        )
        report.failed.append(evaluation.id)
        return
    evaluation.state = EvaluationState.QUEUED
    evaluation.lease_owner = None
    evaluation.lease_token = None
    evaluation.lease_expires_at = None
    evaluation.queued_at = now
    evaluation.deadline_at = dispatch_deadline(settings, now)
    evaluation.progress_done = 0
    audit.record(
        session,
        SYSTEM,
        "evaluation.requeued",
        f"evaluation:{evaluation.id}",
        why=why,
        worker=owner,
        attempts=evaluation.attempts,
        **details,
    )
    report.requeued.append(evaluation.id)
    tracks[evaluation.track].append(evaluation.id)


def _dispatch_after_commit(
    session: Session, dispatcher: Dispatcher | None, tracks: dict[str, list[int]]
) -> None:
    if dispatcher is not None and tracks:
        batches = dict(tracks)

        def send() -> None:
            for track, ids in batches.items():
                dispatcher.dispatch(ids, track)

        after_commit(session, send)


def take_back(
    session: Session,
    settings: Settings,
    worker_id: str,
    *,
    now: datetime,
    dispatcher: Dispatcher | None = None,
    **details: object,
) -> SweepReport:
    """The running evaluations of ``worker_id``, a worker whose process is gone: requeued (or
    failed after the last attempt) at once, and its record marked stopped."""
    report = SweepReport()
    tracks: dict[str, list[int]] = defaultdict(list)
    lost = session.scalars(
        select(Evaluation)
        .where(Evaluation.state == EvaluationState.RUNNING, Evaluation.lease_owner == worker_id)
        .order_by(Evaluation.id)
        .with_for_update()
    ).all()
    for evaluation in lost:
        _requeue_or_fail(
            session, settings, evaluation, "worker_exited", now, report, tracks, **details
        )
    session.execute(
        update(WorkerRecord)
        .where(WorkerRecord.id == worker_id, WorkerRecord.stopped_at.is_(None))
        .values(stopped_at=now, current_evaluation_id=None)
    )
    _dispatch_after_commit(session, dispatcher, tracks)
    session.flush()
    return report


def sweep(
    session: Session,
    settings: Settings,
    *,
    now: datetime,
    dispatcher: Dispatcher | None = None,
    redispatch_all: bool = False,
) -> SweepReport:
    report = SweepReport()
    tracks: dict[str, list[int]] = defaultdict(list)
    stuck = session.scalars(
        select(Evaluation)
        .where(
            Evaluation.state == EvaluationState.RUNNING,
            or_(Evaluation.lease_expires_at < now, Evaluation.deadline_at < now),
        )
        .order_by(Evaluation.id)
        .with_for_update(skip_locked=True)
    ).all()
    for evaluation in stuck:
        lease_lapsed = evaluation.lease_expires_at is not None and evaluation.lease_expires_at < now
        why = "lease_expired" if lease_lapsed else "run_deadline_passed"
        _requeue_or_fail(session, settings, evaluation, why, now, report, tracks)

    overdue_query = select(Evaluation).where(
        Evaluation.state == EvaluationState.QUEUED, Evaluation.id.not_in(report.requeued)
    )
    if not redispatch_all:
        overdue_query = overdue_query.where(
            or_(Evaluation.deadline_at.is_(None), Evaluation.deadline_at < now)
        )
    overdue = session.scalars(
        overdue_query.order_by(
            Evaluation.priority, Evaluation.queued_at, Evaluation.id
        ).with_for_update(skip_locked=True)
    ).all()
    oldest_allowed = now - timedelta(seconds=settings.queue_timeout_seconds)
    for evaluation in overdue:
        if evaluation.queued_at < oldest_allowed:
            _fail(
                session,
                evaluation,
                "no_worker",
                f"no worker took it in {settings.queue_timeout_seconds:.0f} s",
                now,
            )
            report.failed.append(evaluation.id)
            continue
        evaluation.dispatches += 1
        evaluation.deadline_at = dispatch_deadline(settings, now, evaluation.dispatches)
        report.redispatched.append(evaluation.id)
        tracks[evaluation.track].append(evaluation.id)
    if report.redispatched:
        audit.record(
            session,
            SYSTEM,
            "queue.redispatched",
            "queue",
            evaluations=report.redispatched,
            why="broker_restarted" if redispatch_all else "dispatch_deadline_passed",
        )
    _dispatch_after_commit(session, dispatcher, tracks)
    session.flush()
    return report
