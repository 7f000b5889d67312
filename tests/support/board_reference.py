"""A phase's leaderboard by its straightforward definition: the oracle of the fast path.

Every finished evaluation of the result set becomes a :class:`leaderboard.entries.Entry` (summary
decoded, datetimes parsed), :func:`leaderboard.ranking.rank` ranks them, and the counting
evaluations' per-system scores are read with one ``IN`` query. This was the service's board until
:func:`server.boards.computation.board` replaced it with a faster computation of the same rows;
it is kept, unchanged in what it returns, so that the tests can compare the two on randomized
phases and ``bench/`` can measure the fast path against it in the same run.
"""

from __future__ import annotations

from collections import defaultdict

from sqlalchemy import select
from sqlalchemy.orm import Session

from leaderboard.ranking import Entry, rank
from sandbox.verdicts import Verdict
from server.boards.computation import RankedTeam, submission_counts
from server.db.models import (
    Evaluation,
    EvaluationState,
    Phase,
    ResultSet,
    Submission,
    SystemResult,
    Team,
)


def entries(session: Session, result_set: ResultSet) -> tuple[list[Entry], dict[int, int]]:
    """Finished evaluations of non-cancelled, non-disqualified submissions of ``result_set``.

    Returns the ranking entries and a map from each entry (by identity: a submission may have
    several evaluations) to its evaluation id.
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
        .order_by(Evaluation.id)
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
        entry = Entry(
            team=team,
            submission_id=sid,
            submitted_at=created,
            score=score if verdict == Verdict.SCORED.value else None,
            selected=bool(selected),
            columns={f"kind:{k}": v for k, v in kinds.items()},
            order=sid,
        )
        out.append(entry)
        evaluation_of[id(entry)] = eid
    return out, evaluation_of


def reference_board(session: Session, phase: Phase, result_set: ResultSet) -> list[RankedTeam]:
    """The ranked rows of ``result_set``, computed the straightforward way (see the module)."""
    found, evaluation_of = entries(session, result_set)
    ranked = rank(
        found, phase.counting_rule.value, submission_counts=submission_counts(session, phase.id)
    )
    wanted = [evaluation_of[id(r.entry)] for r in ranked]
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
        eid = evaluation_of[id(r.entry)]
        kinds = {
            k.removeprefix("kind:"): v for k, v in r.entry.columns.items() if k.startswith("kind:")
        }
        rows.append(
            RankedTeam(ranked=r, evaluation_id=eid, kinds=kinds, systems=dict(systems[eid]))
        )
    return rows
