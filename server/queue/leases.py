"""Claiming queued evaluations with a lease, renewing it, and giving it back.

A claim moves ``queued -> running`` with a fresh lease token; only the holder of the current token
may renew the lease or record a result. On PostgreSQL the candidate row is locked with ``FOR UPDATE
SKIP LOCKED`` so concurrent workers take different rows; on SQLite the write transaction holds the
database lock. The UPDATE is conditional on the state in both, so a row is never claimed twice.
"""

from __future__ import annotations

import uuid
from collections.abc import Collection
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from server.db.engine import rowcount
from server.db.models import Evaluation, EvaluationState, Phase
from server.queue.deadlines import dispatch_deadline, lease_expiry, run_deadline
from server.services import audit
from server.services.audit import Actor
from server.settings import Settings


@dataclass(frozen=True)
class Claim:
    evaluation_id: int
    token: str
    worker_id: str
    attempt: int
    track: str


def claim(
    session: Session,
    settings: Settings,
    *,
    worker_id: str,
    tracks: Collection[str],
    now: datetime,
    evaluation_id: int | None = None,
) -> Claim | None:
    """Claim ``evaluation_id`` if it is queued, else (None) the next queued row of ``tracks``."""
    if not tracks:
        return None
    query = (
        select(Evaluation.id, Evaluation.track, Phase.budgets)
        .join(Phase, Evaluation.phase_id == Phase.id)
        .where(Evaluation.state == EvaluationState.QUEUED, Evaluation.track.in_(tuple(tracks)))
        .order_by(Evaluation.priority, Evaluation.queued_at, Evaluation.id)
        .limit(1)
        .with_for_update(skip_locked=True, of=Evaluation)
    )
    if evaluation_id is not None:
        query = query.where(Evaluation.id == evaluation_id)
    row = session.execute(query).first()
    if row is None:
        return None
    eid, track, budgets = row
    token = uuid.uuid4().hex
    result = session.execute(
        update(Evaluation)
        .where(Evaluation.id == eid, Evaluation.state == EvaluationState.QUEUED)
        .values(
            state=EvaluationState.RUNNING,
            attempts=Evaluation.attempts + 1,
            lease_owner=worker_id,
            lease_token=token,
            lease_expires_at=lease_expiry(settings, now),
            deadline_at=run_deadline(settings, track, budgets or {}, now),
            started_at=now,
            heartbeat_at=now,
            progress_done=0,
        )
        .returning(Evaluation.attempts)
    )
    attempts = result.scalar_one_or_none()
    if attempts is None:
        return None
    audit.record(
        session,
        Actor.worker(worker_id),
        "evaluation.claimed",
        f"evaluation:{eid}",
        attempt=attempts,
    )
    return Claim(evaluation_id=eid, token=token, worker_id=worker_id, attempt=attempts, track=track)


def renew(
    session: Session,
    settings: Settings,
    lease: Claim,
    *,
    now: datetime,
    progress: tuple[int, int] | None = None,
) -> bool:
    """Extend the lease and store progress; False when the lease is no longer ours."""
    values: dict[str, object] = {
        "lease_expires_at": lease_expiry(settings, now),
        "heartbeat_at": now,
    }
    if progress is not None:
        values["progress_done"], values["progress_total"] = progress
    result = session.execute(
        update(Evaluation)
        .where(
            Evaluation.id == lease.evaluation_id,
            Evaluation.lease_token == lease.token,
            Evaluation.state == EvaluationState.RUNNING,
        )
        .values(**values)
    )
    return rowcount(result) == 1


def release(session: Session, settings: Settings, lease: Claim, *, now: datetime, why: str) -> bool:
    """Give a claimed evaluation back to the queue without counting the attempt (shutdown)."""
    result = session.execute(
        update(Evaluation)
        .where(
            Evaluation.id == lease.evaluation_id,
            Evaluation.lease_token == lease.token,
            Evaluation.state == EvaluationState.RUNNING,
        )
        .values(
            state=EvaluationState.QUEUED,
            attempts=Evaluation.attempts - 1,
            lease_owner=None,
            lease_token=None,
            lease_expires_at=None,
            queued_at=now,
            deadline_at=dispatch_deadline(settings, now),
            progress_done=0,
        )
    )
    released = rowcount(result) == 1
    if released:
        audit.record(
            session,
            Actor.worker(lease.worker_id),
            "evaluation.released",
            f"evaluation:{lease.evaluation_id}",
            why=why,
        )
    return released
