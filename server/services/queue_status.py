"""The queue and the workers as organizers and ``/metrics`` see them.

The evaluation counts take ``hidden``: phase ids whose evaluations are left out (the public
``/metrics`` leaves out phases whose scores participants cannot see yet, see
:func:`server.services.visibility.hidden_phase_ids`); organizers see every phase.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.db.models import Evaluation, EvaluationState, WorkerRecord
from server.settings import Settings


@dataclass(frozen=True)
class WorkerView:
    record: WorkerRecord
    age_s: float
    alive: bool


def _visible(query: Any, hidden: Collection[int]) -> Any:
    """``query`` without the evaluations of the ``hidden`` phases."""
    return query.where(Evaluation.phase_id.not_in(tuple(hidden))) if hidden else query


def by_state(session: Session, hidden: Collection[int] = ()) -> dict[str, int]:
    counts = {s.value: 0 for s in EvaluationState}
    for state, n in session.execute(
        _visible(select(Evaluation.state, func.count(Evaluation.id)), hidden).group_by(
            Evaluation.state
        )
    ):
        counts[EvaluationState(state).value] = int(n)
    return counts


def by_track_state(session: Session, hidden: Collection[int] = ()) -> dict[str, dict[str, int]]:
    out: dict[str, dict[str, int]] = {}
    for track, state, n in session.execute(
        _visible(
            select(Evaluation.track, Evaluation.state, func.count(Evaluation.id)), hidden
        ).group_by(Evaluation.track, Evaluation.state)
    ):
        out.setdefault(track, {s.value: 0 for s in EvaluationState})[
            EvaluationState(state).value
        ] = int(n)
    return out


def by_track_verdict(session: Session, hidden: Collection[int] = ()) -> dict[tuple[str, str], int]:
    rows = session.execute(
        _visible(select(Evaluation.track, Evaluation.verdict, func.count(Evaluation.id)), hidden)
        .where(Evaluation.state == EvaluationState.DONE)
        .group_by(Evaluation.track, Evaluation.verdict)
    )
    return {(track, verdict or "none"): int(n) for track, verdict, n in rows}


def oldest_queued(session: Session, hidden: Collection[int] = ()) -> datetime | None:
    oldest: datetime | None = session.scalar(
        _visible(select(func.min(Evaluation.queued_at)), hidden).where(
            Evaluation.state == EvaluationState.QUEUED
        )
    )
    return oldest


def running(session: Session) -> list[Evaluation]:
    return list(
        session.scalars(
            select(Evaluation)
            .where(Evaluation.state == EvaluationState.RUNNING)
            .order_by(Evaluation.started_at)
        )
    )


def workers(
    session: Session, settings: Settings, now: datetime, *, include_stopped: bool = False
) -> list[WorkerView]:
    query = select(WorkerRecord).order_by(WorkerRecord.id)
    if not include_stopped:
        query = query.where(
            WorkerRecord.stopped_at.is_(None)
            | (WorkerRecord.heartbeat_at >= now - timedelta(hours=1))
        )
    limit = max(3 * settings.heartbeat_seconds, settings.lease_seconds)
    views = []
    for record in session.scalars(query):
        age = (now - record.heartbeat_at).total_seconds()
        views.append(WorkerView(record, age, record.stopped_at is None and age <= limit))
    return views


def robo_isolation(views: list[WorkerView]) -> str:
    runners = {v.record.capabilities.get("robo_runner") for v in views if v.alive}
    if "docker" in runners:
        return "docker"
    if "local" in runners:
        return "local (NO isolation)"
    return "none (ROBO submissions wait for a worker with Docker)"


def durations(session: Session, hidden: Collection[int] = ()) -> list[tuple[str, float]]:
    """(track, seconds) of every finished evaluation that ran."""
    rows = session.execute(
        _visible(
            select(Evaluation.track, Evaluation.started_at, Evaluation.finished_at), hidden
        ).where(
            Evaluation.state == EvaluationState.DONE,
            Evaluation.started_at.is_not(None),
            Evaluation.finished_at.is_not(None),
        )
    )
    return [(t, (f - s).total_seconds()) for t, s, f in rows if s is not None and f is not None]
