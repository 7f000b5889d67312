"""Uploading submissions and reading them back (participants: own team only)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Query, UploadFile, status
from sqlalchemy import func, select

from server.api.deps import Ctx, CurrentUser, Organizer, Principal, ReadSession, WriteSession
from server.api.problems import ApiProblemError, responses
from server.api.schemas.submissions import (
    CancelIn,
    ItemOut,
    ReasonIn,
    SeriesOut,
    SubmissionList,
    SubmissionOut,
)
from server.api.serializers import submissions_out
from server.db.base import utcnow
from server.db.models import ItemResult, Submission
from server.evaluation import series
from server.services import phases as phase_service
from server.services import submissions as submission_service
from server.services.errors import PayloadTooLargeError
from server.services.visibility import can_see_submission, official_result_set, scores_visible

router = APIRouter(prefix="/api/v1", tags=["submissions"], responses=responses(401, 403, 404))


def _visible_submission(session: ReadSession, submission_id: int, viewer: Principal) -> Submission:
    submission = submission_service.get_submission(session, submission_id)
    if not can_see_submission(
        submission.team_id, viewer_team_id=viewer.team_id, organizer=viewer.is_organizer
    ):
        # not "forbidden": another team's submission does not exist as far as you can tell
        raise ApiProblemError(404, "submission_not_found", f"no submission {submission_id}")
    return submission


@router.post(
    "/phases/{phase_id}/submissions",
    response_model=SubmissionOut,
    status_code=status.HTTP_201_CREATED,
    responses=responses(409, 413, 422, 429),
)
def upload(
    phase_id: int,
    file: Annotated[UploadFile, File(description="a CHEM CSV or a ROBO zip / controller.py")],
    read: ReadSession,
    write: WriteSession,
    ctx: Ctx,
    user: CurrentUser,
) -> SubmissionOut:
    """Validate, reserve quota and queue an evaluation, in one transaction.

    A file that breaks a rule is rejected with a problem whose ``code`` is the rule and whose
    ``location`` says where (file, row, column); it costs no quota and nothing is stored.
    """
    phase = phase_service.get_phase(read, phase_id)
    cap = min(
        int(phase.limits.get("max_upload_bytes", ctx.settings.max_upload_bytes)),
        ctx.settings.max_upload_bytes,
    )
    data = file.file.read(cap + 1)
    if len(data) > cap:
        raise PayloadTooLargeError(f"the upload exceeds {cap} bytes", max_bytes=cap)
    filename = (file.filename or "upload").replace("\\", "/").rsplit("/", 1)[-1][:255] or "upload"
    prepared = submission_service.prepare(
        read,
        ctx,
        phase,
        user_id=user.user_id,
        team_id=user.team_id,
        filename=filename,
        data=data,
        now=utcnow(),
    )
    read.rollback()  # end the read snapshot before writing
    sha256 = ctx.blobs.put(prepared.data)
    submission = submission_service.accept(write, ctx, prepared, sha256, user.actor)
    write.flush()
    return submissions_out(write, [submission], user, notices={submission.id: prepared.notices})[0]


@router.get("/phases/{phase_id}/submissions", response_model=SubmissionList)
def list_submissions(
    phase_id: int,
    session: ReadSession,
    user: CurrentUser,
    team: Annotated[str | None, Query(description="organizers: only this team")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> SubmissionList:
    """The caller's team's submissions in the phase, newest first (organizers: every team's)."""
    phase_service.get_phase(session, phase_id)
    query = select(Submission).where(Submission.phase_id == phase_id)
    if not user.is_organizer:
        if user.team_id is None:
            return SubmissionList(items=[], total=0)
        query = query.where(Submission.team_id == user.team_id)
    elif team is not None:
        from server.db.models import Team

        query = query.join(Team, Submission.team_id == Team.id).where(Team.name == team)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(
        query.order_by(Submission.created_at.desc(), Submission.id.desc())
        .limit(limit)
        .offset(offset)
    ).all()
    return SubmissionList(items=submissions_out(session, rows, user), total=int(total))


@router.get("/submissions/{submission_id}", response_model=SubmissionOut)
def get_submission(submission_id: int, session: ReadSession, user: CurrentUser) -> SubmissionOut:
    """State, progress, verdict, score, per-system results, warnings, log tail, provenance.

    Scores and details of a final phase stay hidden from participants until it is published.
    """
    submission = _visible_submission(session, submission_id, user)
    return submissions_out(session, [submission], user)[0]


def _items_allowed(session: ReadSession, submission: Submission, user: Principal) -> int:
    phase = phase_service.get_phase(session, submission.phase_id)
    official = official_result_set(session, phase.id)
    if not scores_visible(phase, official, organizer=user.is_organizer):
        raise ApiProblemError(
            403, "scores_hidden", "the results of this phase are not published yet"
        )
    from server.db.models import Evaluation

    eid = session.scalar(
        select(Evaluation.id).where(
            Evaluation.submission_id == submission.id, Evaluation.result_set_id == official.id
        )
    )
    if eid is None:
        raise ApiProblemError(404, "no_results", "this submission has no official results")
    return eid


@router.get("/submissions/{submission_id}/items", response_model=list[ItemOut])
def list_items(submission_id: int, session: ReadSession, user: CurrentUser) -> list[ItemOut]:
    """Per-instance (CHEM) or per-trajectory (ROBO) results of the official evaluation."""
    submission = _visible_submission(session, submission_id, user)
    eid = _items_allowed(session, submission, user)
    rows = session.execute(
        select(
            ItemResult.item,
            ItemResult.system,
            ItemResult.score,
            ItemResult.terms,
            ItemResult.series.is_not(None),
        )
        .where(ItemResult.evaluation_id == eid)
        .order_by(ItemResult.id)
    ).all()
    return [
        ItemOut(item=i, system=s, score=sc, terms=t, has_series=bool(h)) for i, s, sc, t, h in rows
    ]


@router.get("/submissions/{submission_id}/items/{item}/series", response_model=SeriesOut)
def get_series(submission_id: int, item: str, session: ReadSession, user: CurrentUser) -> SeriesOut:
    """Plot data of one item: the CHEM Y(t) curve, or the ROBO path and controls."""
    submission = _visible_submission(session, submission_id, user)
    eid = _items_allowed(session, submission, user)
    blob = session.scalar(
        select(ItemResult.series).where(ItemResult.evaluation_id == eid, ItemResult.item == item)
    )
    if blob is None:
        raise ApiProblemError(404, "series_not_found", f"no plot data for {item!r}")
    return SeriesOut(item=item, arrays={k: v.tolist() for k, v in series.decode(blob).items()})


@router.post(
    "/submissions/{submission_id}/select", response_model=SubmissionOut, responses=responses(409)
)
def select_submission(
    submission_id: int, session: WriteSession, user: CurrentUser
) -> SubmissionOut:
    """Make this the team's submission that counts (phases with the ``selected`` rule)."""
    submission = _visible_submission(session, submission_id, user)
    submission_service.select_for_ranking(session, submission, user.actor)
    session.flush()
    return submissions_out(session, [submission], user)[0]


@router.post(
    "/submissions/{submission_id}/cancel", response_model=SubmissionOut, responses=responses(409)
)
def cancel(
    submission_id: int, body: CancelIn, session: WriteSession, organizer: Organizer
) -> SubmissionOut:
    """Cancel the submission's queued or running evaluations (organizers; audited)."""
    submission = submission_service.get_submission(session, submission_id)
    submission_service.cancel(session, submission, refund=body.refund, actor=organizer.actor)
    session.flush()
    return submissions_out(session, [submission], organizer)[0]


@router.post(
    "/submissions/{submission_id}/disqualify",
    response_model=SubmissionOut,
    responses=responses(409, 422),
)
def disqualify(
    submission_id: int, body: ReasonIn, session: WriteSession, organizer: Organizer
) -> SubmissionOut:
    """Exclude the submission from every leaderboard (organizers; audited)."""
    submission = submission_service.get_submission(session, submission_id)
    submission_service.disqualify(session, submission, body.reason, organizer.actor)
    session.flush()
    return submissions_out(session, [submission], organizer)[0]
