"""Reruns into new result sets, diffs between result sets, promotion and publication.

Scores never overwrite scores: a rerun creates a result set with fresh evaluations (keyed by
submission, phase, evaluator version and result set) and leaves every other set untouched. A
rerun of chosen submissions carries the parent set's finished evaluations of the other
submissions over as copies, so promoting it changes only what was rerun. Reruns never charge
quota. Exactly one result set per phase is official; publishing makes an on-publish phase's
official scores visible to participants.

A promoted result set holds every active (not cancelled) submission of its phase:

* while a rerun is in progress (some of its evaluations queued or running) and its parent is
  still the official set, every upload to the phase is evaluated into it too
  (:func:`evaluated_into`, read by the accept transaction);
* promoting a set that still lacks some (uploaded after it finished, not finished in the parent
  when a partial rerun was made, or the set has gone stale) first queues them into it and does
  not promote (:func:`promote` returns them; the API answers 409 ``result_set_incomplete``):
  promote it again once they are evaluated.

Promotion keeps the phase's publication: if the official set was published, the promoted one is
published at once (an announced ranking is corrected, not withdrawn); if it was not, it is not.

Concurrency (PostgreSQL, READ COMMITTED): creating a rerun and promoting take the phase row's lock
``FOR UPDATE`` (:func:`lock_phase`) before reading anything, and an upload's accept transaction
takes it ``FOR KEY SHARE`` in its first statement and reads the sets it evaluates into after
that. So a rerun or a promotion waits for the uploads in flight to commit and then sees them, and
an upload that starts meanwhile waits for it and then sees the new set: no interleaving leaves
an upload out of a set it belongs in. The API's one-statement accept on PostgreSQL reads the
sets in its statement's snapshot, which a rerun committed while it waited is not in: it locks
the row ``FOR SHARE`` and checks the phase's ``rerun_generation``, which :func:`lock_phase`
bumps, and writes nothing when it changed (the upload then takes the transaction path). (Uploads
do not wait for one another: their locks share. SQLite serialises every write transaction
anyway.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import and_, bindparam, exists, func, or_, select, update
from sqlalchemy.orm import Session

from server.boards import computation
from server.db.base import utcnow
from server.db.hooks import after_commit
from server.db.models import (
    ACTIVE_STATES,
    Evaluation,
    EvaluationState,
    ItemResult,
    Phase,
    ResultSet,
    Submission,
    SystemResult,
    Team,
)
from server.evaluation.versions import evaluator_version
from server.queue.deadlines import dispatch_deadline
from server.queue.dispatch import Dispatcher
from server.services import audit
from server.services.audit import Actor
from server.services.errors import ConflictError, NotFoundError
from server.services.visibility import official_result_set
from server.settings import Settings

RERUN_PRIORITY = 10


def lock_phase(session: Session, phase_id: int) -> None:
    """Wait for the phase's uploads in flight to commit, and hold off new ones until this
    transaction ends (the phase row ``FOR UPDATE``; SQLite serialises writers anyway).

    The phase's ``rerun_generation`` is bumped too: an upload's one-statement accept
    (:data:`server.services.submissions._ACCEPT_POSTGRES`) locks the row ``FOR SHARE`` and reads
    every other table in its statement's snapshot, which may predate this transaction's commit;
    PostgreSQL re-checks only the locked row's latest version, where the changed generation
    makes the statement write nothing, and the upload takes the transaction path instead."""
    session.execute(select(Phase.id).where(Phase.id == phase_id).with_for_update())
    session.execute(
        update(Phase)
        .where(Phase.id == phase_id)
        .values(rerun_generation=Phase.rerun_generation + 1)
        .execution_options(synchronize_session=False)
    )


def get_result_set(session: Session, result_set_id: int) -> ResultSet:
    rs = session.get(ResultSet, result_set_id)
    if rs is None:
        raise NotFoundError(f"no result set {result_set_id}", code="result_set_not_found")
    return rs


def _copy(session: Session, source: Evaluation, result_set: ResultSet) -> Evaluation:
    copy = Evaluation(
        submission_id=source.submission_id,
        phase_id=source.phase_id,
        result_set_id=result_set.id,
        evaluator_version=source.evaluator_version,
        track=source.track,
        state=source.state,
        priority=source.priority,
        rerun=True,
        attempts=source.attempts,
        queued_at=source.queued_at,
        started_at=source.started_at,
        finished_at=source.finished_at,
        progress_done=source.progress_done,
        progress_total=source.progress_total,
        verdict=source.verdict,
        message=source.message,
        location=source.location,
        score=source.score,
        summary=source.summary,
        warnings=source.warnings,
        log_tail=source.log_tail,
        provenance={**source.provenance, "copied_from_evaluation": source.id},
    )
    session.add(copy)
    session.flush()
    for s in session.scalars(select(SystemResult).where(SystemResult.evaluation_id == source.id)):
        session.add(
            SystemResult(
                evaluation_id=copy.id, system=s.system, kind=s.kind, score=s.score, terms=s.terms
            )
        )
    for i in session.scalars(select(ItemResult).where(ItemResult.evaluation_id == source.id)):
        session.add(
            ItemResult(
                evaluation_id=copy.id,
                item=i.item,
                system=i.system,
                score=i.score,
                terms=i.terms,
                series=i.series,
            )
        )
    return copy


def create_rerun(
    session: Session,
    settings: Settings,
    dispatcher: Dispatcher,
    phase: Phase,
    *,
    submission_ids: list[int] | None,
    name: str | None,
    note: str,
    actor: Actor,
) -> tuple[ResultSet, list[int]]:
    """A new result set with queued evaluations of the chosen (default: all) submissions."""
    lock_phase(session, phase.id)  # before reading the submissions: none in flight is missed
    now = utcnow()
    parent = official_result_set(session, phase.id)
    all_submissions = session.scalars(
        select(Submission)
        .where(Submission.phase_id == phase.id, Submission.cancelled_at.is_(None))
        .order_by(Submission.id)
    ).all()
    if submission_ids is None:
        chosen = list(all_submissions)
    else:
        by_id = {s.id: s for s in all_submissions}
        missing = sorted(set(submission_ids) - set(by_id))
        if missing:
            raise NotFoundError(
                f"not (non-cancelled) submissions of this phase: {missing}",
                code="submission_not_in_phase",
                submissions=missing,
            )
        chosen = [by_id[i] for i in sorted(set(submission_ids))]
    count = (
        session.scalar(select(func.count(ResultSet.id)).where(ResultSet.phase_id == phase.id)) or 0
    )
    result_set = ResultSet(
        phase_id=phase.id,
        name=name or f"rerun-{count}",
        official=False,
        published=False,
        created_at=now,
        created_by_id=actor.user_id,
        parent_id=parent.id,
        note=note,
    )
    session.add(result_set)
    session.flush()
    queued = _queue_into(session, settings, phase, result_set.id, [s.id for s in chosen], now)
    copied = 0
    if submission_ids is not None:
        rerun_ids = {s.id for s in chosen}
        for source in session.scalars(
            select(Evaluation).where(
                Evaluation.result_set_id == parent.id,
                Evaluation.submission_id.not_in(rerun_ids),
                Evaluation.state == EvaluationState.DONE,
            )
        ).all():
            _copy(session, source, result_set)
            copied += 1
    audit.record(
        session,
        actor,
        "result_set.rerun",
        f"result_set:{result_set.id}",
        phase_id=phase.id,
        parent=parent.id,
        evaluations=len(queued),
        copied=copied,
        submissions=None if submission_ids is None else [s.id for s in chosen],
    )
    track = phase.track.name
    after_commit(session, lambda: dispatcher.dispatch(queued, track))
    return result_set, queued


def _queue_into(
    session: Session,
    settings: Settings,
    phase: Phase,
    result_set_id: int,
    submission_ids: list[int],
    now: datetime,
) -> list[int]:
    """Queued rerun evaluations (never charged) of ``submission_ids`` in the result set."""
    version = evaluator_version(phase.track.name)
    queued: list[int] = []
    for submission_id in submission_ids:
        evaluation = Evaluation(
            submission_id=submission_id,
            phase_id=phase.id,
            result_set_id=result_set_id,
            evaluator_version=version,
            track=phase.track.name,
            state=EvaluationState.QUEUED,
            priority=RERUN_PRIORITY,
            rerun=True,
            queued_at=now,
            deadline_at=dispatch_deadline(settings, now),
        )
        session.add(evaluation)
        session.flush()
        queued.append(evaluation.id)
    return queued


_OFFICIAL_ID = (
    select(ResultSet.id)
    .where(ResultSet.phase_id == bindparam("phase_id"), ResultSet.official.is_(True))
    .scalar_subquery()
)
#: a phase's official set and the reruns made from it that are still in progress, in one read
_EVALUATED_INTO = select(
    ResultSet.id, ResultSet.name, ResultSet.published, ResultSet.official
).where(
    ResultSet.phase_id == bindparam("phase_id"),
    or_(
        ResultSet.official.is_(True),
        and_(
            ResultSet.parent_id == _OFFICIAL_ID,
            exists().where(
                Evaluation.result_set_id == ResultSet.id, Evaluation.state.in_(ACTIVE_STATES)
            ),
        ),
    ),
)


@dataclass(frozen=True)
class UploadSets:
    """The result sets a new upload to a phase is evaluated into."""

    official: tuple[int, str, bool] | None  # id, name, published; None: the phase has none
    following: list[int]  # reruns of the official set in progress: never charged


def evaluated_into(session: Session, phase_id: int) -> UploadSets:
    """The official set of the phase and the reruns made from it still in progress. The accept
    transaction reads this after its first statement locked the phase row (see the module
    docstring), so no rerun or promotion can commit in between."""
    official: tuple[int, str, bool] | None = None
    following: list[int] = []
    for rs_id, name, published, is_official in session.connection().execute(
        _EVALUATED_INTO, {"phase_id": phase_id}
    ):
        if is_official:
            official = (int(rs_id), str(name), bool(published))
        else:
            following.append(int(rs_id))
    return UploadSets(official=official, following=sorted(following))


def missing(session: Session, result_set: ResultSet) -> list[int]:
    """Active (not cancelled) submissions of the set's phase with no evaluation in it."""
    evaluated = select(Evaluation.submission_id).where(Evaluation.result_set_id == result_set.id)
    return list(
        session.scalars(
            select(Submission.id)
            .where(
                Submission.phase_id == result_set.phase_id,
                Submission.cancelled_at.is_(None),
                Submission.id.not_in(evaluated),
            )
            .order_by(Submission.id)
        )
    )


def joined(session: Session, result_set: ResultSet) -> list[int]:
    """Submissions uploaded after the set was created and evaluated into it (a rerun's
    newcomers: they are in it because they arrived while it ran, or were added at promotion)."""
    return list(
        session.scalars(
            select(Submission.id)
            .join(Evaluation, Evaluation.submission_id == Submission.id)
            .where(
                Evaluation.result_set_id == result_set.id,
                Submission.created_at > result_set.created_at,
                Evaluation.state != EvaluationState.CANCELLED,
            )
            .order_by(Submission.id)
        )
    )


def counts(session: Session, result_set_id: int) -> dict[str, int]:
    rows = session.execute(
        select(Evaluation.state, func.count(Evaluation.id))
        .where(Evaluation.result_set_id == result_set_id)
        .group_by(Evaluation.state)
    ).all()
    return {EvaluationState(state).value: int(n) for state, n in rows}


def lacking_text(missing: list[int], result_set_id: int) -> str:
    """ "3 submissions of the phase are not in result set 7" (one: "is", "submission")."""
    n = len(missing)
    what = "1 submission of the phase is" if n == 1 else f"{n} submissions of the phase are"
    return f"{what} not in result set {result_set_id}"


@dataclass(frozen=True)
class Promotion:
    """What :func:`promote` did: promoted the set, or queued the submissions it lacked."""

    result_set: ResultSet
    missing: list[int]  # queued into the set instead of promoting it

    @property
    def promoted(self) -> bool:
        return not self.missing


def promote(
    session: Session,
    settings: Settings,
    dispatcher: Dispatcher,
    result_set: ResultSet,
    actor: Actor,
) -> Promotion:
    """Make the set official if it holds every active submission of its phase, all finished.

    A set lacking submissions gets them queued (the caller commits) and is not promoted; one
    with unfinished evaluations is refused (``result_set_incomplete``). The phase's publication
    carries over to the promoted set.
    """
    lock_phase(session, result_set.phase_id)  # uploads in flight commit first, and are seen
    session.refresh(result_set)
    if result_set.official:
        return Promotion(result_set, [])
    lacking = missing(session, result_set)
    if lacking:
        phase = session.get(Phase, result_set.phase_id)
        assert phase is not None  # a foreign key
        queued = _queue_into(session, settings, phase, result_set.id, lacking, utcnow())
        audit.record(
            session,
            actor,
            "result_set.completed",
            f"result_set:{result_set.id}",
            phase_id=phase.id,
            submissions=lacking,
            evaluations=queued,
        )
        track = phase.track.name
        after_commit(session, lambda: dispatcher.dispatch(queued, track))
        return Promotion(result_set, lacking)
    active = computation.active_count(session, result_set.id)
    if active:
        raise ConflictError(
            f"{active} evaluations of this result set are not finished",
            code="result_set_incomplete",
            active=active,
        )
    previous = official_result_set(session, result_set.phase_id)
    session.execute(
        update(ResultSet)
        .where(ResultSet.phase_id == result_set.phase_id, ResultSet.official.is_(True))
        .values(official=False)
    )
    session.flush()
    result_set.official = True
    # the phase's publication carries over (a flag left on a formerly official set does not)
    if not previous.published:
        result_set.published, result_set.published_at = False, None
    elif not result_set.published:
        result_set.published, result_set.published_at = True, utcnow()
    audit.record(
        session,
        actor,
        "result_set.promoted",
        f"result_set:{result_set.id}",
        phase_id=result_set.phase_id,
        previous=previous.id,
        published=result_set.published,
    )
    session.flush()
    return Promotion(result_set, [])


def publish(session: Session, phase: Phase, actor: Actor, *, published: bool = True) -> ResultSet:
    result_set = official_result_set(session, phase.id)
    result_set.published = published
    result_set.published_at = utcnow() if published else None
    audit.record(
        session,
        actor,
        "phase.published" if published else "phase.unpublished",
        f"phase:{phase.id}",
        result_set=result_set.id,
    )
    return result_set


@dataclass(frozen=True)
class RankChange:
    team: str
    rank_before: int | None
    rank_after: int | None
    score_before: float | None
    score_after: float | None


@dataclass(frozen=True)
class SubmissionChange:
    submission_id: int
    team: str
    verdict_before: str | None
    verdict_after: str | None
    score_before: float | None
    score_after: float | None


def _same(a: float | None, b: float | None) -> bool:
    if a is None or b is None:
        return a is b
    return a == b or (math.isnan(a) and math.isnan(b))


def _outcomes(
    session: Session, result_set_id: int
) -> dict[int, tuple[str, str | None, float | None, datetime | None]]:
    rows = session.execute(
        select(
            Evaluation.submission_id,
            Team.name,
            Evaluation.verdict,
            Evaluation.score,
            Evaluation.finished_at,
        )
        .join(Submission, Evaluation.submission_id == Submission.id)
        .join(Team, Submission.team_id == Team.id)
        .where(
            Evaluation.result_set_id == result_set_id, Evaluation.state != EvaluationState.CANCELLED
        )
    ).all()
    return {sid: (team, verdict, score, finished) for sid, team, verdict, score, finished in rows}


def diff(
    session: Session, phase: Phase, before: ResultSet, after: ResultSet
) -> tuple[list[RankChange], list[SubmissionChange], int]:
    """Rank/score changes per team, verdict/score changes per submission, and pending count."""
    if before.phase_id != after.phase_id:
        raise ConflictError(
            "the result sets belong to different phases", code="result_sets_unrelated"
        )
    board_before = {r.ranked.team: r.ranked for r in computation.board(session, phase, before)}
    board_after = {r.ranked.team: r.ranked for r in computation.board(session, phase, after)}
    ranks = []
    for team in sorted(set(board_before) | set(board_after)):
        b, a = board_before.get(team), board_after.get(team)
        rb, ra = (b.rank if b else None), (a.rank if a else None)
        sb, sa = (b.score if b else None), (a.score if a else None)
        if rb != ra or not _same(sb, sa):
            ranks.append(RankChange(team, rb, ra, sb, sa))
    out_before, out_after = _outcomes(session, before.id), _outcomes(session, after.id)
    submissions = []
    for sid in sorted(set(out_before) | set(out_after)):
        b2, a2 = out_before.get(sid), out_after.get(sid)
        vb, va = (b2[1] if b2 else None), (a2[1] if a2 else None)
        sb2, sa2 = (b2[2] if b2 else None), (a2[2] if a2 else None)
        if b2 is None or a2 is None or vb != va or not _same(sb2, sa2):
            team = (b2 or a2)[0]  # type: ignore[index]
            submissions.append(SubmissionChange(sid, team, vb, va, sb2, sa2))
    pending = computation.active_count(session, before.id) + computation.active_count(
        session, after.id
    )
    return ranks, submissions, pending


def result_sets(session: Session, phase_id: int) -> list[ResultSet]:
    return list(
        session.scalars(
            select(ResultSet).where(ResultSet.phase_id == phase_id).order_by(ResultSet.id)
        )
    )
