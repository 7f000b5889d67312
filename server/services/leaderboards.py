"""A phase's leaderboard from a result set: database rows in, :mod:`leaderboard.ranking` out."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from leaderboard.ranking import Entry, Ranked, rank
from sandbox.verdicts import Verdict
from server.db.models import (
    ACTIVE_STATES,
    Evaluation,
    EvaluationState,
    Phase,
    ResultSet,
    Submission,
    SystemResult,
    Team,
)


@dataclass(frozen=True)
class BoardRow:
    ranked: Ranked
    evaluation_id: int
    kinds: dict[str, float | None] = field(default_factory=dict)
    systems: dict[str, float | None] = field(default_factory=dict)


def entries(session: Session, result_set: ResultSet) -> tuple[list[Entry], dict[int, int]]:
    """Finished evaluations of non-cancelled, non-disqualified submissions of ``result_set``.

    Returns the ranking entries and a map submission id -> evaluation id.
    """
    rows = session.execute(
        select(
            Team.name,
            Submission.id,
            Submission.created_at,
            Submission.selected,
            Evaluation.id,
            Evaluation.verdict,
            Evaluation.score,
            Evaluation.summary,
        )
        .join(Submission, Evaluation.submission_id == Submission.id)
        .join(Team, Submission.team_id == Team.id)
        .where(
            Evaluation.result_set_id == result_set.id,
            Evaluation.state == EvaluationState.DONE,
            Submission.cancelled_at.is_(None),
            Submission.disqualified_at.is_(None),
        )
    ).all()
    out = []
    evaluation_of: dict[int, int] = {}
    for team, sid, created, selected, eid, verdict, score, summary in rows:
        kinds = (summary or {}).get("kinds", {}) if isinstance(summary, dict) else {}
        out.append(
            Entry(
                team=team,
                submission_id=sid,
                submitted_at=created,
                score=score if verdict == Verdict.SCORED.value else None,
                selected=bool(selected),
                columns={f"kind:{k}": v for k, v in kinds.items()},
                order=sid,
            )
        )
        evaluation_of[sid] = eid
    return out, evaluation_of


def submission_counts(session: Session, phase_id: int) -> dict[str, int]:
    rows = session.execute(
        select(Team.name, func.count(Submission.id))
        .join(Team, Submission.team_id == Team.id)
        .where(Submission.phase_id == phase_id, Submission.cancelled_at.is_(None))
        .group_by(Team.name)
    ).all()
    return {team: int(n) for team, n in rows}


def active_count(session: Session, result_set_id: int) -> int:
    return int(
        session.scalar(
            select(func.count(Evaluation.id)).where(
                Evaluation.result_set_id == result_set_id, Evaluation.state.in_(ACTIVE_STATES)
            )
        )
        or 0
    )


def board(session: Session, phase: Phase, result_set: ResultSet) -> list[BoardRow]:
    """The ranked rows of ``result_set`` (visibility is the caller's business)."""
    found, evaluation_of = entries(session, result_set)
    ranked = rank(
        found, phase.counting_rule.value, submission_counts=submission_counts(session, phase.id)
    )
    wanted = [evaluation_of[r.entry.submission_id] for r in ranked]
    systems: dict[int, dict[str, float | None]] = defaultdict(dict)
    if wanted:
        for eid, system, score in session.execute(
            select(SystemResult.evaluation_id, SystemResult.system, SystemResult.score)
            .where(SystemResult.evaluation_id.in_(wanted))
            .order_by(SystemResult.evaluation_id, SystemResult.system)
        ):
            systems[eid][system] = score
    rows = []
    for r in ranked:
        eid = evaluation_of[r.entry.submission_id]
        kinds = {
            k.removeprefix("kind:"): v for k, v in r.entry.columns.items() if k.startswith("kind:")
        }
        rows.append(BoardRow(ranked=r, evaluation_id=eid, kinds=kinds, systems=dict(systems[eid])))
    return rows
