"""Database rows -> API models, with the visibility rules applied here, in one place.

Every endpoint that shows a submission, an evaluation or a score goes through these functions, so
a hidden score cannot leak through an endpoint that forgot to check.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session

from server import filenames
from server.api.schemas.accounts import TokenOut, UserOut
from server.api.schemas.competitions import PhaseOut
from server.api.schemas.leaderboards import ResultSetOut
from server.api.schemas.submissions import EvaluationOut, Progress, SubmissionOut, SystemScore
from server.db.models import (
    ApiToken,
    Evaluation,
    EvaluationState,
    Phase,
    ResultSet,
    Submission,
    SystemResult,
    Team,
    User,
)
from server.services import phases as phase_service
from server.services import quota, reruns
from server.services.principal import Principal
from server.services.submissions import Accepted, PreparedUpload
from server.services.visibility import scores_visible


def user_out(user: User) -> UserOut:
    return UserOut(
        id=user.id,
        name=user.name,
        role=user.role,
        team=user.team.name if user.team else None,
        active=user.active,
        created_at=user.created_at,
    )


def token_out(token: ApiToken) -> TokenOut:
    return TokenOut(
        id=token.id,
        user_id=token.user_id,
        prefix=token.prefix,
        label=token.label,
        created_at=token.created_at,
        revoked_at=token.revoked_at,
    )


def phase_out(session: Session, phase: Phase, viewer: Principal | None, now: datetime) -> PhaseOut:
    official = session.scalar(
        select(ResultSet).where(ResultSet.phase_id == phase.id, ResultSet.official.is_(True))
    )
    used = remaining = None
    if viewer is not None and viewer.team_id is not None:
        state = quota.state(session, phase, viewer.team_id)
        used, remaining = state.used, state.remaining
    return PhaseOut(
        id=phase.id,
        competition=phase.track.competition.slug,
        track=phase.track.name,
        name=phase.name,
        title=phase.title,
        opens_at=phase.opens_at,
        closes_at=phase.closes_at,
        is_open=phase_service.is_open(phase, now),
        visibility=phase.visibility,
        published=bool(official and official.published),
        quota=phase.quota,
        counting_rule=phase.counting_rule,
        budgets=phase.budgets,
        limits=phase.limits,
        quota_used=used,
        quota_remaining=remaining,
    )


def evaluation_out(evaluation: Evaluation, result_set: ResultSet) -> EvaluationOut:
    return EvaluationOut(
        id=evaluation.id,
        result_set_id=result_set.id,
        result_set=result_set.name,
        official=result_set.official,
        evaluator_version=evaluation.evaluator_version,
        rerun=evaluation.rerun,
        state=evaluation.state.value,
        attempts=evaluation.attempts,
        progress=Progress(done=evaluation.progress_done, total=evaluation.progress_total),
        verdict=evaluation.verdict,
        score=evaluation.score,
        message=evaluation.message,
        queued_at=evaluation.queued_at,
        started_at=evaluation.started_at,
        finished_at=evaluation.finished_at,
        lease_owner=evaluation.lease_owner,
        lease_expires_at=evaluation.lease_expires_at,
        deadline_at=evaluation.deadline_at,
    )


def result_set_out(session: Session, result_set: ResultSet) -> ResultSetOut:
    counts = reruns.counts(session, result_set.id)
    total = sum(counts.values())
    finished = counts.get("done", 0) + counts.get("cancelled", 0)
    return ResultSetOut(
        id=result_set.id,
        phase_id=result_set.phase_id,
        name=result_set.name,
        official=result_set.official,
        published=result_set.published,
        published_at=result_set.published_at,
        created_at=result_set.created_at,
        parent_id=result_set.parent_id,
        note=result_set.note,
        counts=counts,
        progress=finished / total if total else 1.0,
    )


def submissions_out(
    session: Session,
    submissions: Sequence[Submission],
    viewer: Principal,
    *,
    notices: dict[int, list[str]] | None = None,
) -> list[SubmissionOut]:
    """Serialize submissions (the caller has checked the viewer may see each one)."""
    if not submissions:
        return []
    organizer = viewer.is_organizer
    phase_ids = {s.phase_id for s in submissions}
    phases = {p.id: p for p in (phase_service.get_phase(session, pid) for pid in sorted(phase_ids))}
    sets = {
        rs.id: rs
        for rs in session.scalars(select(ResultSet).where(ResultSet.phase_id.in_(phase_ids)))
    }
    official = {rs.phase_id: rs for rs in sets.values() if rs.official}
    ids = [s.id for s in submissions]
    evaluations: dict[int, list[Evaluation]] = defaultdict(list)
    for evaluation in session.scalars(
        select(Evaluation).where(Evaluation.submission_id.in_(ids)).order_by(Evaluation.id)
    ):
        evaluations[evaluation.submission_id].append(evaluation)
    shown: dict[int, Evaluation | None] = {}
    for s in submissions:
        rs = official.get(s.phase_id)
        match = [e for e in evaluations[s.id] if rs is not None and e.result_set_id == rs.id]
        shown[s.id] = match[-1] if match else None
    visible = {
        s.id: scores_visible(phases[s.phase_id], official.get(s.phase_id), organizer=organizer)
        for s in submissions
    }
    wanted = [e.id for sid, e in shown.items() if e is not None and visible[sid]]
    systems: dict[int, list[SystemScore]] = defaultdict(list)
    if wanted:
        for row in session.scalars(
            select(SystemResult)
            .where(SystemResult.evaluation_id.in_(wanted))
            .order_by(SystemResult.evaluation_id, SystemResult.system)
        ):
            systems[row.evaluation_id].append(
                SystemScore(system=row.system, kind=row.kind, score=row.score, terms=row.terms)
            )
    teams = {
        t.id: t.name
        for t in session.scalars(select(Team).where(Team.id.in_({s.team_id for s in submissions})))
    }
    users = {
        u.id: u.name
        for u in session.scalars(select(User).where(User.id.in_({s.user_id for s in submissions})))
    }
    out = []
    for s in submissions:
        phase = phases[s.phase_id]
        e = shown[s.id]
        see = visible[s.id] and e is not None
        state = (
            EvaluationState.CANCELLED.value
            if s.cancelled_at is not None
            else (e.state.value if e is not None else "not_in_official_results")
        )
        out.append(
            SubmissionOut(
                id=s.id,
                competition=phase.track.competition.slug,
                track=phase.track.name,
                phase=phase.name,
                phase_id=phase.id,
                team=teams[s.team_id],
                user=users[s.user_id],
                filename=filenames.shown(s.filename),
                sha256=s.sha256,
                size=s.size,
                created_at=s.created_at,
                selected=s.selected,
                charged=s.charged,
                cancelled=s.cancelled_at is not None,
                disqualified=s.disqualified_at is not None,
                disqualified_reason=s.disqualified_reason,
                upload_warnings=list(s.upload_info.get("warnings", [])),
                state=state,
                progress=Progress(
                    done=e.progress_done if e else 0, total=e.progress_total if e else 0
                ),
                verdict=e.verdict if e else None,
                score=e.score if see and e else None,
                scores_hidden=not visible[s.id],
                systems=systems.get(e.id, []) if see and e else [],
                summary=e.summary if see and e else {},
                warnings=e.warnings if see and e else [],
                message=e.message if see and e else None,
                location=e.location if see and e else {},
                log_tail=e.log_tail if see and e else None,
                provenance=e.provenance if see and e else None,
                notices=(notices or {}).get(s.id, list(s.upload_info.get("notices", []))),
                evaluations=(
                    [evaluation_out(ev, sets[ev.result_set_id]) for ev in evaluations[s.id]]
                    if organizer
                    else None
                ),
            )
        )
    return out


def accepted_out(
    phase: Phase,
    upload: PreparedUpload,
    accepted: Accepted,
    viewer: Principal,
) -> SubmissionOut:
    """The answer to an upload, from what the accept transaction created (no re-reading): a
    queued evaluation has no results yet, so only the visibility flag needs the rules."""
    official = ResultSet(
        id=accepted.result_set_id,
        phase_id=phase.id,
        official=True,
        published=accepted.result_set_published,
    )
    visible = scores_visible(phase, official, organizer=viewer.is_organizer)
    evaluation = EvaluationOut(
        id=accepted.evaluation_id,
        result_set_id=accepted.result_set_id,
        result_set=accepted.result_set_name,
        official=True,
        evaluator_version=accepted.evaluator_version,
        rerun=False,
        state=EvaluationState.QUEUED.value,
        attempts=0,
        progress=Progress(done=0, total=0),
        verdict=None,
        score=None,
        message=None,
        queued_at=accepted.created_at,
        started_at=None,
        finished_at=None,
        lease_owner=None,
        lease_expires_at=None,
        deadline_at=accepted.deadline_at,
    )
    return SubmissionOut(
        id=accepted.submission_id,
        competition=phase.track.competition.slug,
        track=phase.track.name,
        phase=phase.name,
        phase_id=phase.id,
        team=viewer.team or "",
        user=viewer.name,
        filename=upload.filename,
        sha256=upload.sha256,
        size=len(upload.data),
        created_at=accepted.created_at,
        selected=False,
        charged=True,
        cancelled=False,
        disqualified=False,
        upload_warnings=list(upload.warnings),
        state=EvaluationState.QUEUED.value,
        progress=Progress(done=0, total=0),
        verdict=None,
        score=None,
        scores_hidden=not visible,
        systems=[],
        summary={},
        warnings=[],
        message=None,
        location={},
        log_tail=None,
        provenance=None,
        notices=list(upload.notices),
        evaluations=[evaluation] if viewer.is_organizer else None,
    )
