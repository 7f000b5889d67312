"""The accept path of an upload, and organizer/participant actions on submissions.

Accepting is split so the database write lock is held as briefly as possible:

1. :func:`prepare` (no writes): phase open, size, cheap validation, quota pre-check, notices,
   the sha256 of the bytes;
2. :func:`accept` in ONE write transaction: quota check-and-reserve, the bytes (content-addressed,
   in the database), the ``Submission`` row, the ``Evaluation`` row (``queued``) in the phase's
   official result set (and one in every rerun of it still in progress, so that a promoted rerun
   holds the uploads that arrived while it ran: :func:`server.services.reruns.evaluated_into`),
   the audit event; dispatch happens only after that transaction commits. Its first statement
   locks the phase row ``FOR KEY SHARE`` (uploads share it), so that creating a rerun or
   promoting one, which lock it ``FOR UPDATE``, never interleaves with an upload in a way that
   leaves the upload out of a set (see :mod:`server.services.reruns`).

A bad upload fails in step 1: nothing stored, no quota spent. A quota race lost in step 2 rolls
back everything, bytes included.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Any, BinaryIO

from sqlalchemy import JSON, bindparam, insert, select, text, update
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import Session

from server import filenames
from server.boards import invalidation
from server.context import ServiceContext
from server.db.base import UTCDateTime, utcnow
from server.db.engine import rowcount
from server.db.hooks import after_commit
from server.db.loop_connections import LoopConnections, LoopStatement
from server.db.models import (
    ACTIVE_STATES,
    Evaluation,
    EvaluationState,
    Phase,
    ResultSet,
    Submission,
    WorkerRecord,
)
from server.evaluation.validate import check_upload
from server.evaluation.versions import evaluator_version
from server.queue.deadlines import dispatch_deadline
from server.services import audit, quota, reruns
from server.services.audit import Actor
from server.services.errors import (
    ConflictError,
    ForbiddenError,
    InvalidUploadError,
    NotFoundError,
    PayloadTooLargeError,
    QuotaExceededError,
)
from server.services.phases import check_open
from server.storage import db_blobs
from simulators.errors import SubmissionError


@dataclass(frozen=True)
class PreparedUpload:
    phase_id: int
    track: str
    team_id: int
    user_id: int
    filename: str
    data: bytes
    sha256: str
    info: dict[str, Any]
    warnings: list[dict[str, Any]]
    notices: list[str] = field(default_factory=list)


def robo_notices(session: Session, ctx: ServiceContext, now: datetime) -> list[str]:
    """What a ROBO uploader must know about how (or whether) its controller will run."""
    alive_after = now - timedelta(
        seconds=max(3 * ctx.settings.heartbeat_seconds, ctx.settings.lease_seconds)
    )
    caps = session.scalars(
        select(WorkerRecord.capabilities).where(
            WorkerRecord.stopped_at.is_(None), WorkerRecord.heartbeat_at >= alive_after
        )
    ).all()
    runners = {c.get("robo_runner") for c in caps}
    if "docker" in runners:
        return []
    if "local" in runners:
        return [
            "no Docker engine: this controller will run WITHOUT isolation, as a plain process "
            "(the organizer allowed the local runner)"
        ]
    problems = sorted({str(c.get("robo_problem")) for c in caps if c.get("robo_problem")})
    why = f" ({problems[0]})" if problems else ""
    return [
        "no worker with an isolated runner (Docker) is available: this submission waits in the "
        f"queue until one is; it never runs unisolated{why}"
    ]


def upload_limit(ctx: ServiceContext, phase: Phase) -> int:
    """The most bytes an upload to ``phase`` may have: the phase's cap, never above the server's."""
    server_cap = ctx.settings.max_upload_bytes
    return min(int(phase.limits.get("max_upload_bytes", server_cap)), server_cap)


def upload_filename(client_name: str | None) -> str:
    """The name an upload is stored under (:func:`server.filenames.upload_filename`)."""
    return filenames.upload_filename(client_name)


def prepare(
    session: Session | None,
    ctx: ServiceContext,
    phase: Phase,
    *,
    user_id: int,
    team_id: int | None,
    filename: str,
    data: bytes,
    now: datetime,
    counter: quota.QuotaState | None = None,
) -> PreparedUpload:
    """Every check that needs no write; raises a ServiceError (nothing is stored or charged).

    ``counter`` is the team's quota counter when the caller has read it already (then no
    ``session`` is needed for a CHEM upload); otherwise it is read in ``session``."""
    if team_id is None:
        raise ForbiddenError("only members of a team can submit", code="no_team")
    check_open(phase, now)
    limit = upload_limit(ctx, phase)
    if len(data) > limit:
        raise PayloadTooLargeError(
            f"the upload has {len(data)} bytes; this phase accepts at most {limit}",
            max_bytes=limit,
            size=len(data),
        )
    if not data:
        raise InvalidUploadError(
            "the upload is empty", code="empty_upload", location={"file": filename}
        )
    competition = phase.track.competition
    bundle = ctx.bundle(competition.bundle_path, competition.bundle_checksum)
    try:
        check = check_upload(
            phase.track.name,
            bundle,
            data,
            filename=filename,
            max_bytes=limit,
            allowlist=ctx.settings.image_allowlist(),  # the workers' own: accepted = runnable
        )
    except SubmissionError as exc:
        # a rule about the whole upload (no entry point, too many files) names the upload itself
        location = {"file": filename} | exc.location.as_dict()
        extra = {"rule": exc.rule, "location": location}
        if exc.details:
            extra["details"] = exc.details
        raise InvalidUploadError(exc.message, code=exc.rule, **extra) from exc
    if counter is None:
        assert session is not None
        counter = quota.state(session, phase, team_id)
    current = counter
    if current.remaining is not None and current.remaining <= 0:
        raise QuotaExceededError(
            f"the team has used all {current.limit} uploads of this phase",
            quota=phase.quota,
            granted=current.granted,
            used=current.used,
        )
    notices: list[str] = []
    if phase.track.name == "robo":
        assert session is not None
        notices = robo_notices(session, ctx, now)
    return PreparedUpload(
        phase_id=phase.id,
        track=phase.track.name,
        team_id=team_id,
        user_id=user_id,
        filename=filename,
        data=data,
        sha256=db_blobs.digest(data),
        info=check.info,
        warnings=check.warnings,
        notices=notices,
    )


@dataclass(frozen=True)
class Accepted:
    """What the accept transaction created (enough to answer the upload without re-reading)."""

    submission_id: int
    evaluation_id: int
    result_set_id: int
    result_set_name: str
    result_set_published: bool
    evaluator_version: str
    created_at: datetime
    deadline_at: datetime
    quota_used: int


#: the phase's quota, and its row locked against rerun creation and promotion until the commit
#: (the result sets are read in a later statement, which sees what such a transaction committed
#: while this one waited for it)
_PHASE_QUOTA = (
    select(Phase.quota)
    .where(Phase.id == bindparam("phase_id"))
    .with_for_update(read=True, key_share=True)
)
_INSERT_SUBMISSION = insert(Submission).returning(Submission.id)
_INSERT_EVALUATION = insert(Evaluation).returning(Evaluation.id)


def accept(session: Session, ctx: ServiceContext, upload: PreparedUpload, actor: Actor) -> Accepted:
    """Reserve quota, store the bytes, create the submission and its queued evaluation.

    One write transaction of a few single-row statements (SQLite holds its write lock for this
    long only); the caller's ``with db.write()`` commits, and dispatching follows the commit.
    """
    now = utcnow()
    conn = session.connection()
    phase_row = conn.execute(_PHASE_QUOTA, {"phase_id": upload.phase_id}).first()
    if phase_row is None:
        raise NotFoundError(f"no phase {upload.phase_id}", code="phase_not_found")
    charged = quota.reserve(session, upload.phase_id, phase_row[0], upload.team_id)
    db_blobs.store(session, upload.sha256, upload.data)
    submission_id = conn.execute(
        _INSERT_SUBMISSION,
        {
            "phase_id": upload.phase_id,
            "team_id": upload.team_id,
            "user_id": upload.user_id,
            "filename": upload.filename,
            "sha256": upload.sha256,
            "size": len(upload.data),
            "created_at": now,
            "charged": True,
            "selected": False,
            "upload_info": {
                **upload.info,
                "warnings": upload.warnings,
                "notices": upload.notices,
            },
        },
    ).scalar_one()
    into = reruns.evaluated_into(session, upload.phase_id)
    official = into.official
    if official is None:
        raise NotFoundError(
            f"phase {upload.phase_id} has no official result set", code="no_result_set"
        )
    version = evaluator_version(upload.track)
    deadline = dispatch_deadline(ctx.settings, now)
    evaluation_id = conn.execute(
        _INSERT_EVALUATION,
        {
            "submission_id": submission_id,
            "phase_id": upload.phase_id,
            "result_set_id": official[0],
            "evaluator_version": version,
            "track": upload.track,
            "state": EvaluationState.QUEUED,
            "queued_at": now,
            "deadline_at": deadline,
        },
    ).scalar_one()
    dispatched = [evaluation_id]
    reruns_in_progress = into.following
    for result_set_id in reruns_in_progress:  # never charged: the upload is charged once
        dispatched.append(
            conn.execute(
                _INSERT_EVALUATION,
                {
                    "submission_id": submission_id,
                    "phase_id": upload.phase_id,
                    "result_set_id": result_set_id,
                    "evaluator_version": version,
                    "track": upload.track,
                    "state": EvaluationState.QUEUED,
                    "priority": reruns.RERUN_PRIORITY,
                    "rerun": True,
                    "queued_at": now,
                    "deadline_at": deadline,
                },
            ).scalar_one()
        )
    audit.record(
        session,
        actor,
        "submission.accepted",
        f"submission:{submission_id}",
        phase_id=upload.phase_id,
        sha256=upload.sha256,
        size=len(upload.data),
        evaluation_id=evaluation_id,
        quota_used=charged.used,
        **({"rerun_evaluations": dispatched[1:]} if reruns_in_progress else {}),
    )
    invalidation.changed(session, upload.phase_id)  # Core inserts: counts, pending evaluations
    track = upload.track
    after_commit(session, lambda: ctx.dispatcher.dispatch(dispatched, track))
    return Accepted(
        submission_id=submission_id,
        evaluation_id=evaluation_id,
        result_set_id=official[0],
        result_set_name=official[1],
        result_set_published=bool(official[2]),
        evaluator_version=version,
        created_at=now,
        deadline_at=deadline,
        quota_used=charged.used,
    )


_ACTIVE = ", ".join(f"'{state.value}'" for state in ACTIVE_STATES)

#: :func:`accept` as ONE PostgreSQL statement (data-modifying CTEs), for the common case only:
#: the phase exists with its official result set, no rerun of it is in progress, and its quota
#: is unlimited or positive. The charge (``q``) is the same upsert as :func:`quota.reserve`
#: (``ON CONFLICT DO UPDATE`` locks the counter row and re-checks ``used`` against its latest
#: committed version), and every other row is inserted only from its result: when the quota is
#: spent, or the case is not the common one, the statement writes nothing and returns no row.
#:
#: Reruns: ``ph`` locks the phase row ``FOR SHARE`` (uploads share it; rerun creation and
#: promotion hold it ``FOR UPDATE``, :func:`server.services.reruns.lock_phase`) and requires its
#: ``rerun_generation`` to be the one the upload's target read saw. A rerun or promotion that
#: commits while the statement waits for the lock bumped it: PostgreSQL re-checks the locked
#: row's latest version (the ``NOT EXISTS`` below still sees the older snapshot, which lacks the
#: new set), the generation differs, and nothing is written: the transaction path then reads the
#: sets after taking the lock. One that starts after the lock is taken waits for this statement
#: and then sees its submission.
_ACCEPT_POSTGRES = text(
    f"""
WITH ph AS (
    SELECT p.quota AS quota, rs.id AS rs_id, rs.name AS rs_name, rs.published AS rs_published
    FROM phases p JOIN result_sets rs ON rs.phase_id = p.id AND rs.official
    WHERE p.id = :phase_id AND (p.quota IS NULL OR p.quota > 0)
      AND p.rerun_generation = :rerun_generation
      AND NOT EXISTS (
        SELECT 1 FROM result_sets f
        WHERE f.phase_id = p.id AND f.parent_id = rs.id AND EXISTS (
            SELECT 1 FROM evaluations fe WHERE fe.result_set_id = f.id AND fe.state IN ({_ACTIVE})
        )
      )
    FOR SHARE OF p
), q AS (
    INSERT INTO quota_counters AS c (phase_id, team_id, used, granted)
    SELECT :phase_id, :team_id, 1, 0 FROM ph
    ON CONFLICT (phase_id, team_id) DO UPDATE SET used = c.used + 1
    WHERE (SELECT quota FROM ph) IS NULL OR c.used < (SELECT quota FROM ph) + c.granted
    RETURNING c.used
), b AS (
    INSERT INTO blobs (sha256, size, data, created_at)
    SELECT :sha256, :size, :data, :now FROM q
    ON CONFLICT DO NOTHING
), s AS (
    INSERT INTO submissions
        (phase_id, team_id, user_id, filename, sha256, size, created_at, charged, selected,
         upload_info)
    SELECT :phase_id, :team_id, :user_id, :filename, :sha256, :size, :now, true, false,
        :upload_info
    FROM q
    RETURNING id
), e AS (
    INSERT INTO evaluations
        (submission_id, phase_id, result_set_id, evaluator_version, track, state, priority,
         rerun, attempts, dispatches, queued_at, deadline_at, progress_done, progress_total,
         location, summary, warnings, provenance)
    SELECT s.id, :phase_id, ph.rs_id, :version, :track, '{EvaluationState.QUEUED.value}', 0,
        false, 0, 0, :now, :deadline, 0, 0, '{{}}', '{{}}', '[]', '{{}}'
    FROM s, ph
    RETURNING id
), a AS (
    INSERT INTO audit_events (at, actor, actor_user_id, action, subject, details)
    SELECT :now, :actor, :actor_user_id, 'submission.accepted', 'submission:' || s.id,
        json_build_object('phase_id', :phase_id, 'sha256', :sha256, 'size', :size,
                          'evaluation_id', e.id, 'quota_used', q.used)
    FROM s, e, q
), g AS (
    INSERT INTO board_generations (phase_id, generation)
    SELECT :phase_id, 1 FROM s
    ON CONFLICT (phase_id) DO UPDATE SET generation = board_generations.generation + 1
)
SELECT s.id, e.id, ph.rs_id, ph.rs_name, ph.rs_published, q.used FROM s, e, ph, q
"""
).bindparams(bindparam("upload_info", type_=JSON), bindparam("now", type_=UTCDateTime()),
             bindparam("deadline", type_=UTCDateTime()))  # fmt: skip


def _one_statement_params(
    ctx: ServiceContext, upload: PreparedUpload, actor: Actor, rerun_generation: int
) -> tuple[dict[str, Any], Accepted]:
    """The accept statement's parameters, and the answer with placeholders for what it returns."""
    now = utcnow()
    version = evaluator_version(upload.track)
    deadline = dispatch_deadline(ctx.settings, now)
    params = {
        "phase_id": upload.phase_id,
        "team_id": upload.team_id,
        "user_id": upload.user_id,
        "filename": upload.filename,
        "sha256": upload.sha256,
        "size": len(upload.data),
        "data": upload.data,
        "now": now,
        "deadline": deadline,
        "upload_info": {**upload.info, "warnings": upload.warnings, "notices": upload.notices},
        "version": version,
        "track": upload.track,
        "actor": actor.label,
        "actor_user_id": actor.user_id,
        "rerun_generation": rerun_generation,
    }
    template = Accepted(
        submission_id=0,
        evaluation_id=0,
        result_set_id=0,
        result_set_name="",
        result_set_published=False,
        evaluator_version=version,
        created_at=now,
        deadline_at=deadline,
        quota_used=0,
    )
    return params, template


def _one_statement_accepted(
    ctx: ServiceContext, upload: PreparedUpload, template: Accepted, row: Sequence[Any]
) -> Accepted:
    submission_id, evaluation_id, result_set_id, name, published, used = row
    ctx.dispatcher.dispatch([evaluation_id], upload.track)  # committed: the statement was all
    return dataclasses.replace(
        template,
        submission_id=submission_id,
        evaluation_id=evaluation_id,
        result_set_id=result_set_id,
        result_set_name=name,
        result_set_published=bool(published),
        quota_used=used,
    )


def accept_in_one_statement(
    ctx: ServiceContext, upload: PreparedUpload, actor: Actor, *, rerun_generation: int
) -> Accepted | None:
    """:func:`accept` in one round trip on PostgreSQL, committed, and dispatched; None (nothing
    written) when the upload is not the common case, the quota is spent, or the phase's
    ``rerun_generation`` is no longer the one read with the upload's target (a rerun or a
    promotion since): the caller then runs :func:`accept`, which raises the rule's error or
    takes the path with reruns."""
    if ctx.db.dialect != "postgresql":
        return None
    params, template = _one_statement_params(ctx, upload, actor, rerun_generation)
    with ctx.db.statements() as conn:
        row = conn.execute(_ACCEPT_POSTGRES, params).first()
    if row is None:
        return None
    return _one_statement_accepted(ctx, upload, template, row)


class AsyncAccepts:
    """:func:`accept_in_one_statement` awaited on the event loop's own connections
    (:mod:`server.db.loop_connections`): the same statement with the same bound values, without
    a hop to the thread pool or SQLAlchemy's execution; a statement waiting on a lock (the
    quota counter, the phase row during a rerun's creation) waits without blocking the loop."""

    def __init__(self, connections: LoopConnections, dialect: Dialect) -> None:
        self.connections = connections
        self.statement = LoopStatement(_ACCEPT_POSTGRES, dialect)

    async def accept(
        self, ctx: ServiceContext, upload: PreparedUpload, actor: Actor, *, rerun_generation: int
    ) -> Accepted | None:
        params, template = _one_statement_params(ctx, upload, actor, rerun_generation)
        row = await self.connections.first(self.statement, params)
        if row is None:
            return None
        return _one_statement_accepted(ctx, upload, template, row)


@dataclass(frozen=True)
class Uploaded:
    """An accepted upload: the phase it went to, what was checked and what was created."""

    phase: Phase
    prepared: PreparedUpload
    accepted: Accepted


def upload(
    ctx: ServiceContext,
    find_phase: Callable[[Session], Phase | None],
    stream: BinaryIO,
    client_filename: str | None,
    *,
    user_id: int,
    team_id: int | None,
    actor: Actor,
) -> Uploaded | None:
    """The one upload path of the API and the upload form: read the stream (never more than one
    byte over the cap), :func:`prepare` in a read transaction (no lock held), :func:`accept` in
    one write transaction. ``None`` when ``find_phase`` finds no phase; a rule broken raises the
    ServiceError that names it (nothing stored, no quota spent)."""
    with ctx.db.read() as session:
        phase = find_phase(session)
        if phase is None:
            return None
        cap = upload_limit(ctx, phase)
        data = stream.read(cap + 1)
        if len(data) > cap:
            raise PayloadTooLargeError(f"the upload exceeds {cap} bytes", max_bytes=cap)
        prepared = prepare(
            session,
            ctx,
            phase,
            user_id=user_id,
            team_id=team_id,
            filename=upload_filename(client_filename),
            data=data,
            now=utcnow(),
        )
    with ctx.db.write() as session:  # quota, bytes, rows and audit: one transaction
        accepted = accept(session, ctx, prepared, actor)
    return Uploaded(phase=phase, prepared=prepared, accepted=accepted)


def upload_to(
    ctx: ServiceContext,
    phase: Phase,
    counter: quota.QuotaState,
    data: bytes,
    client_filename: str | None,
    *,
    user_id: int,
    team_id: int | None,
    actor: Actor,
) -> Uploaded:
    """:func:`upload` of a CHEM file whose phase and quota counter were read with the token
    (:mod:`server.services.upload_target`): the same checks, then the accept in one statement
    on PostgreSQL (:func:`accept_in_one_statement`), else in one write transaction."""
    prepared = prepare_to(
        ctx, phase, counter, data, client_filename, user_id=user_id, team_id=team_id
    )
    accepted = accept_in_one_statement(
        ctx, prepared, actor, rerun_generation=phase.rerun_generation
    )
    if accepted is None:
        accepted = accept_in_transaction(ctx, prepared, actor)
    return Uploaded(phase=phase, prepared=prepared, accepted=accepted)


def prepare_to(
    ctx: ServiceContext,
    phase: Phase,
    counter: quota.QuotaState,
    data: bytes,
    client_filename: str | None,
    *,
    user_id: int,
    team_id: int | None,
) -> PreparedUpload:
    """:func:`prepare` of :func:`upload_to` (no database: the target came with the token)."""
    assert phase.track.name != "robo"  # its notices need a read of the workers: upload()
    cap = upload_limit(ctx, phase)
    if len(data) > cap:
        raise PayloadTooLargeError(f"the upload exceeds {cap} bytes", max_bytes=cap)
    return prepare(
        None,
        ctx,
        phase,
        user_id=user_id,
        team_id=team_id,
        filename=upload_filename(client_filename),
        data=data,
        now=utcnow(),
        counter=counter,
    )


def accept_in_transaction(ctx: ServiceContext, prepared: PreparedUpload, actor: Actor) -> Accepted:
    """:func:`accept` in one write transaction (it raises the rule's error or joins reruns)."""
    with ctx.db.write() as session:  # quota, bytes, rows and audit: one transaction
        return accept(session, ctx, prepared, actor)


def get_submission(session: Session, submission_id: int) -> Submission:
    submission = session.get(Submission, submission_id)
    if submission is None:
        raise NotFoundError(f"no submission {submission_id}", code="submission_not_found")
    return submission


def cancel(session: Session, submission: Submission, *, refund: bool, actor: Actor) -> int:
    """Cancel every queued or running evaluation of the submission; returns how many.

    The submission is marked cancelled by a conditional UPDATE (``cancelled_at IS NULL``), which
    takes its row lock on PostgreSQL (SQLite: the write lock): of concurrent calls exactly one
    cancels, and only it refunds; the others wait for its commit and get ``already_cancelled``.
    """
    now = utcnow()
    won = session.execute(
        update(Submission)
        .where(Submission.id == submission.id, Submission.cancelled_at.is_(None))
        .values(cancelled_at=now)
        .returning(Submission.charged)
        .execution_options(synchronize_session=False)
    ).first()
    session.refresh(submission)
    if won is None:
        raise ConflictError("the submission is already cancelled", code="already_cancelled")
    result = session.execute(
        update(Evaluation)
        .where(Evaluation.submission_id == submission.id, Evaluation.state.in_(ACTIVE_STATES))
        .values(
            state=EvaluationState.CANCELLED,
            finished_at=now,
            lease_token=None,
            lease_expires_at=None,
            deadline_at=None,
        )
    )
    refunded = False
    if refund and won.charged:
        submission.charged = False
        quota.refund(session, submission.phase_id, submission.team_id)
        refunded = True
    cancelled = rowcount(result)
    audit.record(
        session,
        actor,
        "submission.cancelled",
        f"submission:{submission.id}",
        evaluations_cancelled=cancelled,
        refunded=refunded,
    )
    invalidation.changed(session, submission.phase_id)  # Core updates
    return cancelled


def disqualify(session: Session, submission: Submission, reason: str, actor: Actor) -> None:
    if submission.disqualified_at is not None:
        raise ConflictError("the submission is already disqualified", code="already_disqualified")
    submission.disqualified_at = utcnow()
    submission.disqualified_reason = reason
    audit.record(
        session, actor, "submission.disqualified", f"submission:{submission.id}", reason=reason
    )


def select_for_ranking(session: Session, submission: Submission, actor: Actor) -> None:
    """Mark the one submission of the team that counts under the ``selected`` rule.

    Only while the phase is open and its results are not published, for organizers too: a
    choice made later would rewrite a ranking already closed or already announced (withdraw the
    publication first to change one)."""
    if submission.cancelled_at is not None:
        raise ConflictError(
            "a cancelled submission cannot be selected", code="submission_cancelled"
        )
    phase = session.get(Phase, submission.phase_id)
    assert phase is not None  # a foreign key
    if phase.closes_at is not None and utcnow() >= phase.closes_at:
        raise ConflictError(
            f"the phase closed at {phase.closes_at.isoformat()}: the submission that counts can "
            "no longer be chosen",
            code="phase_closed",
            closes_at=phase.closes_at,
        )
    published = session.scalar(
        select(ResultSet.id).where(
            ResultSet.phase_id == phase.id,
            ResultSet.official.is_(True),
            ResultSet.published.is_(True),
        )
    )
    if published is not None:
        raise ConflictError(
            "the phase's results are published: the submission that counts can no longer be chosen",
            code="phase_published",
            result_set=published,
        )
    session.execute(
        update(Submission)
        .where(
            Submission.phase_id == submission.phase_id,
            Submission.team_id == submission.team_id,
            Submission.id != submission.id,
        )
        .values(selected=False)
    )
    submission.selected = True
    audit.record(session, actor, "submission.selected", f"submission:{submission.id}")
    invalidation.changed(session, submission.phase_id)  # the Core update of the others
