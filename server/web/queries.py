"""Read-only queries the pages need that the service layer has no reason to offer (lists for
organizers and participants, a submission's evaluation and stored results, live-update versions).

Visibility is not decided here: callers pass what they fetched through
:mod:`server.services.visibility` before anything reaches a template.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from datetime import datetime, timedelta

from sqlalchemy import func, select
from sqlalchemy.orm import Session, defer, joinedload

from server.db.models import (
    ACTIVE_STATES,
    Competition,
    Evaluation,
    EvaluationState,
    ItemResult,
    Phase,
    ResultSet,
    Submission,
    SystemResult,
    Team,
    Track,
)

SCORED = "scored"


def competitions(session: Session) -> list[Competition]:
    """Every hosted competition, in the order they were added (lbd2021, loaded first, first)."""
    return list(
        session.scalars(
            select(Competition)
            .options(joinedload(Competition.tracks).joinedload(Track.phases))
            .order_by(Competition.id)
        ).unique()
    )


def competition(session: Session, slug: str | None = None) -> Competition | None:
    """The competition named ``slug``; without one, the first loaded (the one the URLs of one
    competition per server meant)."""
    query = select(Competition).options(joinedload(Competition.tracks).joinedload(Track.phases))
    if slug is not None:
        query = query.where(Competition.slug == slug)
    return session.scalar(query.order_by(Competition.id).limit(1))


def competition_count(session: Session) -> int:
    return int(session.scalar(select(func.count(Competition.id))) or 0)


def phases(session: Session, competition_id: int) -> list[Phase]:
    """Every phase of the competition, tracks in creation order, phases in creation order."""
    return list(
        session.scalars(
            select(Phase)
            .join(Track, Phase.track_id == Track.id)
            .options(joinedload(Phase.track))
            .where(Track.competition_id == competition_id)
            .order_by(Track.id, Phase.id)
        )
    )


def official(session: Session, phase_id: int) -> ResultSet | None:
    return session.scalar(
        select(ResultSet).where(ResultSet.phase_id == phase_id, ResultSet.official.is_(True))
    )


def result_set_version(session: Session, result_set_id: int) -> tuple[int, str]:
    """(active evaluations, a version string that changes whenever a result is recorded)."""
    row = session.execute(
        select(
            func.count(Evaluation.id).filter(Evaluation.state.in_(ACTIVE_STATES)),
            func.count(Evaluation.id).filter(Evaluation.state == EvaluationState.DONE),
            func.max(Evaluation.finished_at),
            func.count(Evaluation.id),
        ).where(Evaluation.result_set_id == result_set_id)
    ).one()
    active, done, last, total = row
    last_text = last.isoformat() if last is not None else "-"
    return int(active or 0), _digest(f"{result_set_id}:{total}:{done}:{last_text}")


def hidden_version(result_set_id: int, published: bool) -> str:
    """The version tag of a board whose scores the viewer cannot see (no activity in it)."""
    return _digest(f"hidden:{result_set_id}:{published}")


def _digest(text: str) -> str:
    """An opaque version tag: changes with ``text`` and reveals nothing of it (hidden phases)."""
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def evaluation_for(
    session: Session, submission: Submission, *, organizer: bool
) -> Evaluation | None:
    """The evaluation a page shows for a submission: the one in its phase's official result set
    (as the API does); organizers fall back to the latest one (a rerun not promoted yet)."""
    evaluations = sorted(submission.evaluations, key=lambda e: e.id)
    if not evaluations:
        return None
    official_set = official(session, submission.phase_id)
    if official_set is not None:
        for evaluation in reversed(evaluations):
            if evaluation.result_set_id == official_set.id:
                return evaluation
    return evaluations[-1] if organizer else None


def submission_with_context(session: Session, submission_id: int) -> Submission | None:
    return session.scalar(
        select(Submission)
        .options(
            joinedload(Submission.phase).joinedload(Phase.track).joinedload(Track.competition),
            joinedload(Submission.team),
            joinedload(Submission.evaluations),
        )
        .where(Submission.id == submission_id)
    )


def system_results(session: Session, evaluation_id: int) -> list[SystemResult]:
    return list(
        session.scalars(
            select(SystemResult)
            .where(SystemResult.evaluation_id == evaluation_id)
            .order_by(SystemResult.system)
        )
    )


def item_results(session: Session, evaluation_id: int, *, with_series: bool) -> list[ItemResult]:
    """Per-instance or per-trajectory rows in item order; ``with_series`` loads the plot blobs."""
    query = select(ItemResult).where(ItemResult.evaluation_id == evaluation_id)
    if not with_series:
        query = query.options(defer(ItemResult.series))
    return list(session.scalars(query.order_by(ItemResult.item)))


def item_result(session: Session, evaluation_id: int, item: str) -> ItemResult | None:
    return session.scalar(
        select(ItemResult).where(ItemResult.evaluation_id == evaluation_id, ItemResult.item == item)
    )


def queue_position(session: Session, evaluation: Evaluation) -> int:
    """1-based position of a queued evaluation (lower priority value and older run first)."""
    ahead = session.scalar(
        select(func.count(Evaluation.id)).where(
            Evaluation.state == EvaluationState.QUEUED,
            (Evaluation.priority < evaluation.priority)
            | (
                (Evaluation.priority == evaluation.priority)
                & (Evaluation.queued_at < evaluation.queued_at)
            ),
        )
    )
    return int(ahead or 0) + 1


@dataclass(frozen=True)
class EvaluationRow:
    """An evaluation with the names the organizer tables show."""

    evaluation: Evaluation
    team: str
    track: str
    phase: str
    competition: str = ""  # its title


def _evaluation_rows(
    session: Session, *where: object, order: object, limit: int, competition_id: int | None
) -> list[EvaluationRow]:
    if competition_id is not None:
        where = (*where, Track.competition_id == competition_id)
    rows = session.execute(
        select(Evaluation, Team.name, Track.name, Phase.name, Competition.title)
        .join(Submission, Evaluation.submission_id == Submission.id)
        .join(Team, Submission.team_id == Team.id)
        .join(Phase, Evaluation.phase_id == Phase.id)
        .join(Track, Phase.track_id == Track.id)
        .join(Competition, Track.competition_id == Competition.id)
        .where(*where)  # type: ignore[arg-type]
        .order_by(order)  # type: ignore[arg-type]
        .limit(limit)
    ).all()
    return [EvaluationRow(e, team, track, phase, title) for e, team, track, phase, title in rows]


def waiting(
    session: Session, limit: int = 50, *, competition_id: int | None = None
) -> list[EvaluationRow]:
    return _evaluation_rows(
        session,
        Evaluation.state == EvaluationState.QUEUED,
        order=Evaluation.queued_at,
        limit=limit,
        competition_id=competition_id,
    )


def running(
    session: Session, limit: int = 200, *, competition_id: int | None = None
) -> list[EvaluationRow]:
    return _evaluation_rows(
        session,
        Evaluation.state == EvaluationState.RUNNING,
        order=Evaluation.started_at,
        limit=limit,
        competition_id=competition_id,
    )


def recent_failures(
    session: Session, since: datetime, limit: int = 25, *, competition_id: int | None = None
) -> list[EvaluationRow]:
    return _evaluation_rows(
        session,
        Evaluation.state == EvaluationState.DONE,
        Evaluation.verdict != SCORED,
        Evaluation.finished_at >= since,
        order=Evaluation.finished_at.desc(),
        limit=limit,
        competition_id=competition_id,
    )


def failure_counts(
    session: Session, since: datetime, *, competition_id: int | None = None
) -> list[tuple[str, int, datetime | None]]:
    """(verdict, count, latest) of failed evaluations finished since ``since``, most frequent
    first; of one competition's phases with ``competition_id``."""
    query = select(Evaluation.verdict, func.count(Evaluation.id), func.max(Evaluation.finished_at))
    if competition_id is not None:
        query = (
            query.join(Phase, Evaluation.phase_id == Phase.id)
            .join(Track, Phase.track_id == Track.id)
            .where(Track.competition_id == competition_id)
        )
    rows = session.execute(
        query.where(
            Evaluation.state == EvaluationState.DONE,
            Evaluation.verdict != SCORED,
            Evaluation.finished_at >= since,
        )
        .group_by(Evaluation.verdict)
        .order_by(func.count(Evaluation.id).desc())
    ).all()
    return [(str(v), int(n), last) for v, n, last in rows]


def status_version(session: Session) -> str:
    """Changes whenever any evaluation changes state or progress (for the organizer page)."""
    row = session.execute(
        select(
            func.count(Evaluation.id),
            func.sum(Evaluation.progress_done),
            func.max(Evaluation.finished_at),
            func.max(Evaluation.started_at),
            func.count(Evaluation.id).filter(Evaluation.state.in_(ACTIVE_STATES)),
        )
    ).one()
    return _digest(":".join("-" if v is None else str(v) for v in row))


@dataclass(frozen=True)
class TeamSubmission:
    submission: Submission
    track: str
    phase: Phase
    evaluation: Evaluation | None


def team_submissions(session: Session, team_id: int, limit: int = 200) -> list[TeamSubmission]:
    """A team's submissions, newest first, each with its evaluation in the official result set."""
    submissions = session.scalars(
        select(Submission)
        .options(
            joinedload(Submission.phase).joinedload(Phase.track).joinedload(Track.competition),
            joinedload(Submission.evaluations),
        )
        .where(Submission.team_id == team_id)
        .order_by(Submission.id.desc())
        .limit(limit)
    ).unique()
    out = []
    officials: dict[int, int | None] = {}
    for s in submissions:
        if s.phase_id not in officials:
            rs = official(session, s.phase_id)
            officials[s.phase_id] = rs.id if rs else None
        evaluations = sorted(s.evaluations, key=lambda e: e.id)
        chosen = next(
            (e for e in reversed(evaluations) if e.result_set_id == officials[s.phase_id]), None
        )
        out.append(TeamSubmission(s, s.phase.track.name, s.phase, chosen))
    return out


def since(now: datetime, days: float) -> datetime:
    return now - timedelta(days=days)
