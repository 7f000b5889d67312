"""Uploading submissions and reading them back (participants: own team only)."""

from __future__ import annotations

import io
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Request, Response, status
from fastapi.security import HTTPAuthorizationCredentials
from sqlalchemy import func, select
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from server.api.deps import Ctx, CurrentUser, Organizer, bearer
from server.api.params import DbCount, DbId
from server.api.problems import ApiProblemError, responses
from server.api.schemas.submissions import (
    CancelIn,
    ItemOut,
    ReasonIn,
    SeriesOut,
    SubmissionList,
    SubmissionOut,
)
from server.api.serializers import accepted_out, submissions_out
from server.api.uploads import UPLOAD_BODY, UploadForm, read_upload, upload_slot
from server.context import ServiceContext
from server.db.models import Evaluation, ItemResult, Submission, Team
from server.evaluation import series
from server.services import phases as phase_service
from server.services import submissions as submission_service
from server.services import upload_target
from server.services.errors import NotFoundError
from server.services.principal import Principal
from server.services.upload_target import UploadTarget
from server.services.visibility import can_see_submission, official_result_set, scores_visible

router = APIRouter(prefix="/api/v1", tags=["submissions"], responses=responses(401, 403, 404))


def _visible_submission(session: Session, submission_id: int, viewer: Principal) -> Submission:
    submission = submission_service.get_submission(session, submission_id)
    if not can_see_submission(
        submission.team_id, viewer_team_id=viewer.team_id, organizer=viewer.is_organizer
    ):
        # not "forbidden": another team's submission does not exist as far as you can tell
        raise ApiProblemError(404, "submission_not_found", f"no submission {submission_id}")
    return submission


async def _uploader(
    phase_id: DbId,
    ctx: Ctx,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
) -> UploadTarget:
    """The uploader (as :data:`CurrentUser` finds it: the same 401 problems) with the phase and
    the team's quota counter, in one statement (:mod:`server.services.upload_target`)."""
    if credentials is None:
        raise ApiProblemError(401, "unauthenticated", "this endpoint needs an API token")
    reads = ctx.upload_targets
    if reads is not None:  # PostgreSQL: on the event loop's own connections, no thread hop
        target = await reads.read(credentials.credentials, phase_id)
    else:
        target = await run_in_threadpool(
            upload_target.read, ctx.db, credentials.credentials, phase_id
        )
    if target is None:
        raise ApiProblemError(401, "invalid_token", "the token is unknown or revoked")
    return target


@router.post(
    "/phases/{phase_id}/submissions",
    response_model=SubmissionOut,
    status_code=status.HTTP_201_CREATED,
    responses=responses(400, 409, 413, 422, 429),
    openapi_extra=UPLOAD_BODY,
)
async def upload(
    phase_id: DbId,
    request: Request,
    ctx: Ctx,
    target: Annotated[UploadTarget, Depends(_uploader)],
) -> Response:
    """Validate, reserve quota and queue an evaluation, in one transaction.

    The body is multipart with one ``file``: a CHEM CSV or a ROBO zip / controller.py. It is read
    only once the token is checked, and a user may have ``max_concurrent_uploads`` uploads in
    progress at once (429 beyond). A file that breaks a rule is rejected with a problem whose
    ``code`` is the rule and whose ``location`` says where (file, row, column); it costs no quota
    and nothing is stored.
    """
    user = target.identity
    async with upload_slot(user.user_id, ctx.settings.max_concurrent_uploads):
        form = await read_upload(request, max_bytes=ctx.settings.max_upload_bytes)
        accepts = ctx.upload_accepts
        phase, counter = target.phase, target.quota
        if (
            accepts is None
            or phase is None
            or counter is None
            or phase.track.name == "robo"
            or len(form.data) > ON_LOOP_BYTES
        ):
            return await run_in_threadpool(_accept_upload, ctx, phase_id, target, form, user)
        # PostgreSQL, a CHEM file of ordinary size: checked here (about a millisecond of CPU,
        # which a worker thread would hold the interpreter lock for anyway) and accepted by
        # the one statement awaited on the event loop: no hop to the thread pool
        prepared = submission_service.prepare_to(
            ctx, phase, counter, form.data, form.filename,
            user_id=user.user_id, team_id=user.team_id,
        )  # fmt: skip
        accepted = await accepts.accept(
            ctx, prepared, user.actor, rerun_generation=phase.rerun_generation
        )
        if accepted is None:  # not the common case (a rerun, a spent quota): the transaction
            accepted = await run_in_threadpool(
                submission_service.accept_in_transaction, ctx, prepared, user.actor
            )
        return _answer(submission_service.Uploaded(phase, prepared, accepted), user)


#: the largest CHEM upload checked on the event loop (larger ones: in the thread pool, so that
#: one big file does not hold up every other request of the process for its whole check)
ON_LOOP_BYTES = 1 << 20


def _accept_upload(
    ctx: ServiceContext, phase_id: int, target: UploadTarget, form: UploadForm, user: Principal
) -> Response:
    if target.phase is None:
        raise NotFoundError(f"no phase {phase_id}", code="phase_not_found")  # as get_phase
    if target.phase.track.name == "robo" or target.quota is None:
        found = submission_service.upload(
            ctx,
            lambda session: phase_service.get_phase(session, phase_id),
            io.BytesIO(form.data),
            form.filename,
            user_id=user.user_id,
            team_id=user.team_id,
            actor=user.actor,
        )
        assert found is not None  # get_phase raises phase_not_found instead
        uploaded = found
    else:  # CHEM: the phase and the quota counter came with the token
        uploaded = submission_service.upload_to(
            ctx,
            target.phase,
            target.quota,
            form.data,
            form.filename,
            user_id=user.user_id,
            team_id=user.team_id,
            actor=user.actor,
        )
    return _answer(uploaded, user)


def _answer(uploaded: submission_service.Uploaded, user: Principal) -> Response:
    # a SubmissionOut, built and checked from what was created (no re-reading)
    out = accepted_out(uploaded.phase, uploaded.prepared, uploaded.accepted, user)
    return Response(out.model_dump_json(), status_code=201, media_type="application/json")


@router.get("/phases/{phase_id}/submissions", response_model=SubmissionList)
def list_submissions(
    phase_id: DbId,
    ctx: Ctx,
    user: CurrentUser,
    team: Annotated[str | None, Query(description="organizers: only this team")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
    offset: Annotated[DbCount, Query()] = 0,
) -> SubmissionList:
    """The caller's team's submissions in the phase, newest first (organizers: every team's)."""
    with ctx.db.read() as session:
        phase_service.get_phase(session, phase_id)
        query = select(Submission).where(Submission.phase_id == phase_id)
        if not user.is_organizer:
            if user.team_id is None:
                return SubmissionList(items=[], total=0)
            query = query.where(Submission.team_id == user.team_id)
        elif team is not None:
            query = query.join(Team, Submission.team_id == Team.id).where(Team.name == team)
        total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
        rows = session.scalars(
            query.order_by(Submission.created_at.desc(), Submission.id.desc())
            .limit(limit)
            .offset(offset)
        ).all()
        return SubmissionList(items=submissions_out(session, rows, user), total=int(total))


@router.get("/submissions/{submission_id}", response_model=SubmissionOut)
def get_submission(submission_id: DbId, ctx: Ctx, user: CurrentUser) -> SubmissionOut:
    """State, progress, verdict, score, per-system results, warnings, log tail, provenance.

    Scores and details of a final phase stay hidden from participants until it is published.
    """
    with ctx.db.read() as session:
        submission = _visible_submission(session, submission_id, user)
        return submissions_out(session, [submission], user)[0]


def _official_evaluation(session: Session, submission: Submission, user: Principal) -> int:
    phase = phase_service.get_phase(session, submission.phase_id)
    official = official_result_set(session, phase.id)
    if not scores_visible(phase, official, organizer=user.is_organizer):
        raise ApiProblemError(
            403, "scores_hidden", "the results of this phase are not published yet"
        )
    eid = session.scalar(
        select(Evaluation.id).where(
            Evaluation.submission_id == submission.id, Evaluation.result_set_id == official.id
        )
    )
    if eid is None:
        raise ApiProblemError(404, "no_results", "this submission has no official results")
    return eid


@router.get("/submissions/{submission_id}/items", response_model=list[ItemOut])
def list_items(submission_id: DbId, ctx: Ctx, user: CurrentUser) -> list[ItemOut]:
    """Per-instance (CHEM) or per-trajectory (ROBO) results of the official evaluation."""
    with ctx.db.read() as session:
        submission = _visible_submission(session, submission_id, user)
        eid = _official_evaluation(session, submission, user)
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
            ItemOut(item=i, system=s, score=sc, terms=t, has_series=bool(h))
            for i, s, sc, t, h in rows
        ]


@router.get("/submissions/{submission_id}/items/{item}/series", response_model=SeriesOut)
def get_series(submission_id: DbId, item: str, ctx: Ctx, user: CurrentUser) -> SeriesOut:
    """Plot data of one item: the CHEM Y(t) curve, or the ROBO path and controls."""
    with ctx.db.read() as session:
        submission = _visible_submission(session, submission_id, user)
        eid = _official_evaluation(session, submission, user)
        blob = session.scalar(
            select(ItemResult.series).where(
                ItemResult.evaluation_id == eid, ItemResult.item == item
            )
        )
    if blob is None:
        raise ApiProblemError(404, "series_not_found", f"no plot data for {item!r}")
    return SeriesOut(item=item, arrays={k: v.tolist() for k, v in series.decode(blob).items()})


@router.post(
    "/submissions/{submission_id}/select", response_model=SubmissionOut, responses=responses(409)
)
def select_submission(submission_id: DbId, ctx: Ctx, user: CurrentUser) -> SubmissionOut:
    """Make this the team's submission that counts (phases with the ``selected`` rule).

    Only while the phase is open and its results unpublished: afterwards a 409 problem
    (``phase_closed``, ``phase_published``) and the ranking stays as it is."""
    with ctx.db.write() as session:
        submission = _visible_submission(session, submission_id, user)
        submission_service.select_for_ranking(session, submission, user.actor)
        session.flush()
        return submissions_out(session, [submission], user)[0]


@router.post(
    "/submissions/{submission_id}/cancel", response_model=SubmissionOut, responses=responses(409)
)
def cancel(submission_id: DbId, body: CancelIn, ctx: Ctx, organizer: Organizer) -> SubmissionOut:
    """Cancel the submission's queued or running evaluations (organizers; audited).

    With ``refund`` the upload is given back to the team's quota. Exactly one of concurrent
    calls cancels (and refunds); the others get a 409 ``already_cancelled``."""
    with ctx.db.write() as session:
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
    submission_id: DbId, body: ReasonIn, ctx: Ctx, organizer: Organizer
) -> SubmissionOut:
    """Exclude the submission from every leaderboard (organizers; audited)."""
    with ctx.db.write() as session:
        submission = submission_service.get_submission(session, submission_id)
        submission_service.disqualify(session, submission, body.reason, organizer.actor)
        session.flush()
        return submissions_out(session, [submission], organizer)[0]
