"""A phase's leaderboard from a result set: database rows in, ranked rows out.

The rows are those of the straightforward definition (``tests/support/board_reference.py``: every finished
evaluation an :class:`~leaderboard.entries.Entry`, ranked by :func:`leaderboard.ranking.rank`,
per-system scores of the counting evaluations), computed in a way that costs tens of
milliseconds for 10,000 teams instead of most of a second, because every upload and every result
invalidates the cached boards and the next view computes them again:

* two Core statements read only what ranking needs: the result set's finished evaluations
  (submission, id, score if scored) and the phase's non-cancelled submissions (team, id,
  selected, disqualified, stored time) in the database's order of ``(created_at, id)``;
  ``summary`` is not read and no datetime is parsed. That order is the ranking's
  ``(submitted_at, order, submission_id)`` order (``order`` is the submission id): PostgreSQL
  compares the instants, and SQLite compares SQLAlchemy's fixed-width ISO text of naive UTC
  (``UTCDateTime``), whose text order is time order;
* one pass over the submissions counts each team's submissions and keeps its latest, last
  scored, best and last selected entry: the counting rules without per-team lists or datetime
  comparisons, and no separate count query;
* the counting evaluations' per-kind means, per-system scores and submission times never change
  once an evaluation is done, so :mod:`server.boards.figures` reads them only for
  evaluations the previous board did not count (usually one), instead of an ``IN`` query over
  every team's evaluation; the board rows built from them are reused while their rank, count,
  team, selection and score are unchanged.

The result set must be one of ``phase``'s (every evaluation of it is of a submission of the
phase: every path that creates evaluations makes them so).

``tests/server/test_board_fast_path.py`` checks on randomized phases (ties, NaN and missing
scores, disqualified and cancelled submissions, the three counting rules, several result sets,
SQLite and PostgreSQL) that both computations give equal rows.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import bindparam, case, func, select, type_coerce
from sqlalchemy.engine import Connection
from sqlalchemy.orm import Session
from sqlalchemy.types import NullType

from leaderboard.entries import CountingRule, Entry, Ranked
from leaderboard.ranking import standings
from sandbox.verdicts import Verdict
from server.boards import figures
from server.db.models import (
    ACTIVE_STATES,
    Evaluation,
    EvaluationState,
    Phase,
    ResultSet,
    Submission,
    Team,
)


@dataclass(frozen=True, slots=True)
class RankedTeam:
    """One ranked team with its counting evaluation's per-kind and per-system figures.

    Rows, and the per-kind and per-system maps they share with
    :mod:`server.boards.figures`, are reused by later boards while nothing in them
    changes: read them, never mutate them.
    """

    ranked: Ranked
    evaluation_id: int
    kinds: dict[str, float | None] = field(default_factory=dict)
    systems: dict[str, float | None] = field(default_factory=dict)


_RAW = NullType()  # read as the driver returns it: converted only for the rows that count

_SUBMISSIONS = (
    select(
        Submission.team_id,
        Team.name,
        Submission.id,
        type_coerce(Submission.created_at, _RAW),
        Submission.selected,
        Submission.disqualified_at.is_(None),
    )
    .join_from(Submission, Team, Submission.team_id == Team.id)
    .where(Submission.phase_id == bindparam("phase_id"), Submission.cancelled_at.is_(None))
    .order_by(Submission.created_at, Submission.id)
)
"""The phase's non-cancelled submissions, earliest first (the database's order of the stored
times): (team id, team, submission, stored time, selected, not disqualified)."""

_EVALUATIONS = (
    select(
        Evaluation.submission_id,
        Evaluation.id,
        case((Evaluation.verdict == Verdict.SCORED.value, Evaluation.score)),
    )
    .where(
        Evaluation.result_set_id == bindparam("result_set_id"),
        Evaluation.state == EvaluationState.DONE,
    )
    .order_by(Evaluation.id)
)
"""The result set's finished evaluations: (submission, evaluation, score if scored)."""


def submission_counts(session: Session, phase_id: int) -> dict[str, int]:
    """Non-cancelled submissions per team name in the phase (what a board row shows)."""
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


BATCH = 256
"""Rows fetched at a time: each batch is dropped once read, so the tens of thousands of rows of
a board never outlive a young garbage-collector generation (kept, they made every board pay a
full collection of the process's heap)."""


@dataclass
class _Entries:
    """A board's submissions in time order and its entries, as columns of plain values, and per
    team (by id) its submission count and the index of its latest, last scored, best and last
    selected entry: each counting rule's running choice, as
    :func:`leaderboard.ranking.counting_entry` makes it (the time order is the ranking's, so no
    datetime needs comparing). Plain lists and int-to-int dicts, which the garbage collector
    does not track."""

    # per submission (position in time order)
    team_id: list[int] = field(default_factory=list)
    team: list[str] = field(default_factory=list)
    submission_id: list[int] = field(default_factory=list)
    stored_created: list[Any] = field(default_factory=list)
    selected: list[Any] = field(default_factory=list)
    # per entry (in time order): its submission's position, evaluation and score
    position: list[int] = field(default_factory=list)
    evaluation_id: list[int] = field(default_factory=list)
    score: list[float | None] = field(default_factory=list)
    # per team
    submitted: dict[int, int] = field(default_factory=dict)
    latest: dict[int, int] = field(default_factory=dict)
    last_scored: dict[int, int] = field(default_factory=dict)
    best: dict[int, int] = field(default_factory=dict)
    last_selected: dict[int, int] = field(default_factory=dict)

    def counting(self, rule: CountingRule) -> list[int]:
        """Index of each team's counting entry (teams without entries have none)."""
        chosen = self.best if rule is CountingRule.BEST else self.last_scored
        selected = self.last_selected if rule is CountingRule.SELECTED else {}
        out = []
        for team_id, latest in self.latest.items():
            index = selected.get(team_id)
            if index is None:
                index = chosen.get(team_id, latest)
            out.append(index)
        return out


def _entries(connection: Connection, phase_id: int, result_set_id: int) -> _Entries:
    """Every finished evaluation of an eligible (non-cancelled, not disqualified) submission of
    the result set becomes an entry; every non-cancelled submission counts for its team.

    No path makes two finished evaluations of one submission in one result set (another
    evaluator version is another result set); should one hold them, each is an entry, in
    evaluation order, and among a submission's entries (equal in time) the first one counts as
    its latest, as :func:`leaderboard.ranking.counting_entry`'s ``max`` picks it."""
    evaluation_of: dict[int, int] = {}
    score_of: dict[int, Any] = {}
    evaluations = 0
    for batch in connection.execute(_EVALUATIONS, {"result_set_id": result_set_id}).partitions(
        BATCH
    ):
        sids, eids, scores_ = zip(*batch, strict=True)
        evaluation_of.update(zip(sids, eids, strict=True))
        score_of.update(zip(sids, scores_, strict=True))
        evaluations += len(batch)
    several: dict[int, list[tuple[int, Any]]] = {}
    if len(evaluation_of) != evaluations:  # see the docstring: read them again, all of them
        for row_sid, row_eid, row_score in connection.execute(
            _EVALUATIONS, {"result_set_id": result_set_id}
        ):
            several.setdefault(row_sid, []).append((row_eid, row_score))
    out = _Entries()
    submitted, latest, last_scored, best, last_selected = (
        out.submitted,
        out.latest,
        out.last_scored,
        out.best,
        out.last_selected,
    )
    scores = out.score
    add_position, add_evaluation, add_score = (
        out.position.append,
        out.evaluation_id.append,
        scores.append,
    )
    counted = Counter[int]()
    first = 0
    for subs in connection.execute(_SUBMISSIONS, {"phase_id": phase_id}).partitions(BATCH):
        team_ids, teams, sids, created, selected, eligible = zip(*subs, strict=True)
        out.team_id.extend(team_ids)
        out.team.extend(teams)
        out.submission_id.extend(sids)
        out.stored_created.extend(created)
        out.selected.extend(selected)
        counted.update(team_ids)
        for position, team_id, sid, chosen, ok in zip(
            range(first, first + len(subs)), team_ids, sids, selected, eligible, strict=True
        ):
            eid = evaluation_of.get(sid) if ok else None
            if eid is None:
                continue
            if several and len(several[sid]) > 1:
                _add_several(out, position, team_id, several[sid], chosen)
                continue
            score = score_of[sid]
            index = len(scores)
            add_position(position)
            add_evaluation(eid)
            add_score(score)
            latest[team_id] = index  # time order: each entry is the latest so far
            if score is not None and score == score:  # a score (not None, not NaN)
                last_scored[team_id] = index
                if team_id not in best or score < scores[best[team_id]]:
                    best[team_id] = index  # strict: the earliest of equal scores
            if chosen:
                last_selected[team_id] = index
        first += len(subs)
    submitted.update(counted)
    return out


def _add_several(
    out: _Entries, position: int, team_id: int, evaluations: list[tuple[int, Any]], chosen: Any
) -> None:
    """The entries of one submission with several finished evaluations (see :func:`_entries`)."""
    scores, latest_scored = out.score, False
    for k, (eid, score) in enumerate(evaluations):
        index = len(scores)
        out.position.append(position)
        out.evaluation_id.append(eid)
        scores.append(score)
        if k == 0:
            out.latest[team_id] = index
            if chosen:
                out.last_selected[team_id] = index
        if score is not None and score == score:
            if not latest_scored:
                out.last_scored[team_id] = index
                latest_scored = True
            best = out.best.get(team_id)
            if best is None or score < scores[best]:
                out.best[team_id] = index


def board(session: Session, phase: Phase, result_set: ResultSet) -> list[RankedTeam]:
    """The ranked rows of ``result_set`` (visibility is the caller's business): those of the
    straightforward definition (``tests/support/board_reference.py``), computed as the module
    says."""
    if result_set.phase_id != phase.id:
        raise ValueError(f"result set {result_set.id} is not one of phase {phase.id}'s")
    connection = session.connection()
    found = _entries(connection, phase.id, result_set.id)
    scores = found.score
    if not scores:
        return []
    # the entry index is time order: the ranking's tie-break
    ranked_indexes = standings(scores, found.counting(CountingRule(phase.counting_rule.value)))
    counting = [i for i, _ in ranked_indexes]
    positions, eids = found.position, found.evaluation_id
    sids, created = found.submission_id, found.stored_created
    store = figures.store_for(connection)
    read_figures = store.columns(
        connection, result_set.id, counting, positions, eids, sids, created
    )
    submitted, team_ids, names, selected_ = (
        found.submitted,
        found.team_id,
        found.team,
        found.selected,
    )
    kept: dict[int, figures.Columns] = {}
    out: list[RankedTeam] = []
    for (index, current_rank), columns in zip(ranked_indexes, read_figures, strict=True):
        score = scores[index]
        p = positions[index]
        team, selected = names[p], bool(selected_[p])
        count = submitted[team_ids[p]]
        row = columns.row
        entry = None if row is None else row.ranked.entry
        if (
            entry is None
            or entry.team != team
            or entry.selected is not selected
            or entry.score != score  # NaN: always rebuilt
        ):
            sid = sids[p]
            entry = Entry(team, sid, columns.submitted_at, score, selected, columns.columns, sid)
            row = None
        if row is None or row.ranked.rank != current_rank or row.ranked.submission_count != count:
            ranked = Ranked(current_rank, team, entry, count)
            eid = eids[index]
            row = columns.row = RankedTeam(ranked, eid, columns.kinds, columns.systems)
        kept[eids[index]] = columns
        out.append(row)
    store.keep(result_set.id, kept)
    return out
