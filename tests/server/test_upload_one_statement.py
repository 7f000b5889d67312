"""The PostgreSQL accept in one statement (data-modifying CTEs) writes exactly the rows the
transaction path writes -- quota counter, bytes, submission, evaluation, audit event, board
generation -- and writes nothing where it does not apply (a spent quota, a rerun in progress),
leaving those to the transaction path. On SQLite the transaction path runs, and the same API
answers hold."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any

import pytest
from conftest import ChemFiles, accepted, upload
from fastapi.testclient import TestClient
from sqlalchemy import select, update
from tests_server_helpers import auth

from server.context import ServiceContext
from server.db.base import utcnow
from server.db.engine import Database
from server.db.models import (
    ApiToken,
    AuditEvent,
    BoardGeneration,
    Evaluation,
    QuotaCounter,
    StoredBlob,
    Submission,
)
from server.services import submissions as submission_service
from server.services import upload_target
from server.services.audit import Actor
from server.services.quota import QuotaState
from server.services.tokens import hash_token
from server.settings import Settings

_SKIP = {"id", "submission_id", "created_at", "queued_at", "deadline_at", "at", "subject"}


def _row(obj: Any) -> dict[str, Any]:
    return {c.key: getattr(obj, c.key) for c in obj.__table__.c if c.key not in _SKIP}


def _written(db: Database, submission_id: int) -> dict[str, Any]:
    with db.read() as session:
        sub = session.get(Submission, submission_id)
        assert sub is not None
        evaluations = session.scalars(
            select(Evaluation).where(Evaluation.submission_id == submission_id)
        ).all()
        event = session.scalars(
            select(AuditEvent).where(AuditEvent.subject == f"submission:{submission_id}")
        ).one()
        blob = session.get(StoredBlob, sub.sha256)
        assert blob is not None
        details = dict(event.details)
        assert details.pop("evaluation_id") == evaluations[0].id
        assert event.subject == f"submission:{submission_id}"
        return {
            "submission": _row(sub),
            "evaluations": [_row(e) for e in evaluations],
            "event": {**_row(event), "details": details},
            "blob": (bytes(blob.data), blob.size),
        }


def _prepared(
    ctx: ServiceContext, phase_id: int, team_id: int, user_id: int, data: bytes
) -> submission_service.PreparedUpload:
    with ctx.db.read() as session:
        from server.services.phases import get_phase

        phase = get_phase(session, phase_id)
        return submission_service.prepare(
            session, ctx, phase, user_id=user_id, team_id=team_id, filename="submission.csv",
            data=data, now=utcnow(),
        )  # fmt: skip


@pytest.mark.parametrize("where", ["thread", "event_loop"])
def test_one_statement_writes_what_the_transaction_writes(
    where: str,
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    phase_id = competition[("chem", "validation")]
    make_user("alice", team="team-a")
    ctx: ServiceContext = client.app.state.ctx  # type: ignore[attr-defined]
    from server.db.models import User

    with db.read() as session:
        user = session.scalars(select(User).where(User.name == "alice")).one()
        user_id, team_id = user.id, user.team_id
    assert team_id is not None
    actor = Actor(label=f"user:{user_id}:alice", user_id=user_id)
    first = _prepared(ctx, phase_id, team_id, user_id, chem_files.ajoo)
    second = _prepared(ctx, phase_id, team_id, user_id, chem_files.zero)

    with db.write() as session:
        by_transaction = submission_service.accept(session, ctx, first, actor)
    if where == "event_loop":  # the API's CHEM path on PostgreSQL (AsyncAccepts)
        accepts = ctx.upload_accepts
        if db.dialect != "postgresql":
            assert accepts is None  # SQLite: the transaction path only
            return
        assert accepts is not None
        one = asyncio.run(accepts.accept(ctx, second, actor, rerun_generation=0))
        assert ctx.loop_connections is not None
        ctx.loop_connections.close()
    else:
        one = submission_service.accept_in_one_statement(ctx, second, actor, rerun_generation=0)
    if db.dialect != "postgresql":
        assert one is None  # SQLite: the transaction path only
        return
    assert one is not None
    assert (one.quota_used, by_transaction.quota_used) == (2, 1)
    assert (one.result_set_id, one.result_set_name, one.result_set_published) == (
        by_transaction.result_set_id, by_transaction.result_set_name,
        by_transaction.result_set_published,
    )  # fmt: skip
    a = _written(db, by_transaction.submission_id)
    b = _written(db, one.submission_id)
    for written in (a, b):
        written["submission"].pop("sha256")
        written["submission"].pop("size")
        written["event"]["details"].pop("sha256")
        written["event"]["details"].pop("size")
        written["event"]["details"].pop("quota_used")
        written["blob"] = None
    assert a == b
    assert b["event"]["action"] == "submission.accepted"
    with db.read() as session:
        counter = session.get(QuotaCounter, (phase_id, team_id))
        generation = session.get(BoardGeneration, phase_id)
        assert counter is not None
        assert generation is not None
        assert counter.used == 2
        assert generation.generation >= 2  # each accept bumped it


def test_one_statement_writes_nothing_when_the_quota_is_spent(
    client: TestClient,
    db: Database,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    phase_id = competition[("chem", "validation")]
    r = client.patch(f"/api/v1/phases/{phase_id}", json={"quota": 1}, headers=auth(organizer))
    assert r.status_code == 200, r.text
    token = make_user("bob", team="team-b")
    accepted(client, token, phase_id, chem_files.ajoo)
    ctx: ServiceContext = client.app.state.ctx  # type: ignore[attr-defined]
    from server.db.models import User

    with db.read() as session:
        user = session.scalars(select(User).where(User.name == "bob")).one()
        assert user.team_id is not None
        prepared = submission_service.prepare(
            None, ctx, _phase(ctx, phase_id), user_id=user.id, team_id=user.team_id,
            filename="submission.csv", data=chem_files.zero, now=utcnow(),
            counter=QuotaState(quota=5, used=0, granted=0),  # a stale read: the statement decides
        )  # fmt: skip
        before = session.scalars(select(Submission.id)).all()
    actor = Actor(label="user:x", user_id=None)
    assert (
        submission_service.accept_in_one_statement(ctx, prepared, actor, rerun_generation=0) is None
    )
    with db.read() as session:
        assert session.scalars(select(Submission.id)).all() == before
        counter = session.get(QuotaCounter, (phase_id, user.team_id))
        assert counter is not None
        assert counter.used == 1
    # through the API: the transaction path raises the quota rule
    response = upload(client, token, phase_id, chem_files.zero)
    assert response.status_code == 429, response.text
    assert response.json()["code"] == "quota_exceeded"


def _phase(ctx: ServiceContext, phase_id: int) -> Any:
    with ctx.db.read() as session:
        from server.services.phases import get_phase

        return get_phase(session, phase_id)


def _fields(target: upload_target.UploadTarget | None) -> Any:
    """Everything an upload reads of its target, as plain values."""
    if target is None:
        return None
    phase = target.phase
    return (
        target.identity,
        target.quota,
        None
        if phase is None
        else (
            {key: getattr(phase, key) for key in upload_target._PHASE_KEYS},
            phase.track.id,
            phase.track.name,
            {key: getattr(phase.track.competition, key) for key in upload_target._COMPETITION_KEYS},
        ),
    )


def test_the_target_read_on_the_event_loop_is_the_thread_pools(
    client: TestClient,
    db: Database,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    """PostgreSQL reads an upload's target on the event loop (no thread hop): the same values
    as the statement in the pool, for a counter, no counter, no such phase, a revoked token."""
    if db.dialect != "postgresql":
        pytest.skip("SQLite reads the target in the thread pool only")
    ctx: ServiceContext = client.app.state.ctx  # type: ignore[attr-defined]
    reads = ctx.upload_targets
    assert reads is not None
    phase_id = competition[("chem", "validation")]
    r = client.patch(
        f"/api/v1/phases/{phase_id}",
        json={"quota": 7, "closes_at": "2031-01-02T03:04:05+00:00"},
        headers=auth(organizer),
    )
    assert r.status_code == 200, r.text
    token = make_user("carol", team="team-c")
    accepted(client, token, phase_id, chem_files.ajoo)
    loner = make_user("dave", team="team-d")  # no upload yet: no counter row

    async def both(token: str, phase: int) -> tuple[Any, Any]:
        return _fields(await reads.read(token, phase)), _fields(
            upload_target.read(db, token, phase)
        )

    for who, phase in (
        (token, phase_id),
        (loner, phase_id),
        (token, 2**31 - 1),
        ("nope", phase_id),
    ):
        on_loop, in_pool = asyncio.run(both(who, phase))
        assert on_loop == in_pool
    on_loop, _ = asyncio.run(both(token, phase_id))
    assert on_loop[1] == QuotaState(quota=7, used=1, granted=0)
    assert on_loop[2][0]["closes_at"] == datetime(2031, 1, 2, 3, 4, 5, tzinfo=UTC)
    assert asyncio.run(both("nope", phase_id)) == (None, None)
    with db.write() as session:
        session.execute(
            update(ApiToken)
            .where(ApiToken.token_hash == hash_token(token))
            .values(revoked_at=utcnow())
        )
    assert asyncio.run(both(token, phase_id)) == (None, None)
    reads.connections.close()
