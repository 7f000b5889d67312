"""The Celery queue's parts, in-process: the dispatcher against a real Redis (routing by track,
never blocking, keeping ids while Redis is down), the janitor's reaction to a broker restart and
its re-dispatch backoff, the task body of ``lbd worker`` (claims conditionally, stands aside
while draining), and which tracks a worker takes."""

from __future__ import annotations

import base64
import json
import os
import time
from collections.abc import Callable
from datetime import timedelta
from pathlib import Path
from typing import Any

import pytest
from celery.exceptions import Reject
from conftest import ChemFiles, accepted
from fastapi.testclient import TestClient
from service_stack import free_port, redis_server, wait_for
from sqlalchemy import select, update

from server.db.base import utcnow
from server.db.engine import Database
from server.db.models import AuditEvent, Evaluation, EvaluationState
from server.queue import janitor
from server.queue.capabilities import Capabilities
from server.queue.celery_app import TASK
from server.queue.celery_dispatch import CeleryDispatcher
from server.queue.celery_worker import CeleryWorker, WorkerSetupError, resolve_tracks
from server.queue.deadlines import REDISPATCH_BACKOFF_CAP, dispatch_deadline
from server.queue.janitor_loop import JanitorLoop
from server.queue.recording import Recorded
from server.settings import Settings
from tests.support.dispatch import RecordingDispatcher


def messages(client: Any, queue: str) -> list[int]:
    """The evaluation ids of the ``lbd.evaluate`` messages waiting in a Redis list."""
    ids = []
    for raw in client.lrange(queue, 0, -1):
        message = json.loads(raw)
        assert message["headers"]["task"] == TASK
        args, _kwargs, _embed = json.loads(base64.b64decode(message["body"]))
        ids.extend(args)
    return sorted(ids)


@pytest.fixture
def queued(
    client: TestClient,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> Callable[[int], list[int]]:
    """Upload n CHEM files; returns their submission ids (each with one queued evaluation)."""
    token = make_user("cq", "Celery")

    def make(n: int = 1) -> list[int]:
        out = []
        for _ in range(n):
            created = accepted(client, token, competition[("chem", "validation")], chem_files.ajoo)
            out.append(int(created["id"]))
        return out

    return make


def evaluation_ids(db: Database) -> list[int]:
    with db.read() as session:
        return list(session.scalars(select(Evaluation.id).order_by(Evaluation.id)))


# ------------------------------------------------------------------------------ dispatcher


@pytest.mark.redis
def test_dispatcher_routes_each_track_to_its_queue(tmp_path: Path) -> None:
    url = os.environ["LBD_TEST_REDIS_URL"].rsplit("/", 1)[0] + "/11"
    import redis

    client = redis.Redis.from_url(url)
    client.flushdb()
    dispatcher = CeleryDispatcher(Settings(data_dir=tmp_path, redis_url=url)).start()
    try:
        dispatcher.dispatch([1, 2], "chem")
        dispatcher.dispatch([3], "robo")
        assert dispatcher.flush(10)
        assert messages(client, "lbd.chem") == [1, 2]
        assert messages(client, "lbd.robo") == [3]
        assert dispatcher.published == 3
        assert dispatcher.broker_epoch() == client.info("server")["run_id"]
    finally:
        dispatcher.stop()
        client.flushdb()


@pytest.mark.redis
def test_dispatcher_looks_up_unknown_tracks_in_the_database(
    settings: Settings, db: Database, queued: Callable[[int], list[int]]
) -> None:
    queued(2)
    ids = evaluation_ids(db)
    url = os.environ["LBD_TEST_REDIS_URL"].rsplit("/", 1)[0] + "/12"
    import redis

    client = redis.Redis.from_url(url)
    client.flushdb()
    dispatcher = CeleryDispatcher(settings.model_copy(update={"redis_url": url}), db).start()
    try:
        dispatcher.dispatch(ids)  # no track given
        assert dispatcher.flush(10)
        assert messages(client, "lbd.chem") == ids
        assert client.llen("lbd.robo") == 0
    finally:
        dispatcher.stop()
        client.flushdb()


@pytest.mark.redis
def test_dispatcher_never_blocks_and_publishes_once_redis_is_back(tmp_path: Path) -> None:
    port = free_port()
    down = Settings(data_dir=tmp_path, redis_url=f"redis://127.0.0.1:{port}/0")
    dispatcher = CeleryDispatcher(down).start()
    try:
        t0 = time.monotonic()
        for i in range(50):
            dispatcher.dispatch([i], "chem")
        assert time.monotonic() - t0 < 1.0  # a request never waits for the broker
        assert dispatcher.flush(15)
        assert dispatcher.pending == 50
        assert dispatcher.failures >= 1
        assert dispatcher.broker_epoch() is None
        from service_stack import RedisServer

        server = RedisServer(port, tmp_path)
        server.start()
        try:
            wait_for(lambda: dispatcher.pending == 0, 30, "the kept ids to be published")
            assert messages(server.client(), "lbd.chem") == list(range(50))
        finally:
            server.kill()
    finally:
        dispatcher.stop(timeout=2)


@pytest.mark.redis
def test_broker_epoch_changes_when_redis_restarts(tmp_path: Path) -> None:
    with redis_server(tmp_path) as server:
        dispatcher = CeleryDispatcher(Settings(data_dir=tmp_path, redis_url=server.url))
        before = dispatcher.broker_epoch()
        assert before
        assert dispatcher.broker_epoch() == before
        server.restart()
        after = dispatcher.broker_epoch()
        assert after
        assert after != before
        dispatcher.app.close()


# ------------------------------------------------------------------------------ janitor


class _RestartingBroker(RecordingDispatcher):
    def __init__(self) -> None:
        super().__init__()
        self.epoch: str | None = "run-1"

    def broker_epoch(self) -> str | None:
        return self.epoch


def test_janitor_redispatches_every_queued_row_after_a_broker_restart(
    db: Database, settings: Settings, queued: Callable[[int], list[int]]
) -> None:
    queued(3)
    ids = evaluation_ids(db)
    broker = _RestartingBroker()
    loop = JanitorLoop(settings, db, broker)
    assert not loop.sweep_once().changed  # first sight of the broker; nothing is overdue
    assert not loop.sweep_once().changed
    broker.epoch = None  # unreachable: nothing learnt, nothing done
    assert not loop.sweep_once().changed
    broker.epoch = "run-2"  # it came back empty
    report = loop.sweep_once()
    assert report.redispatched == ids
    assert broker.dispatched == ids
    assert broker.tracks == ["chem"] * 3
    assert not loop.sweep_once().changed  # once per restart
    with db.read() as session:
        events = session.scalars(
            select(AuditEvent).where(AuditEvent.action == "queue.redispatched")
        ).all()
    assert [e.details["why"] for e in events] == ["broker_restarted"]


def test_redispatch_waits_twice_as_long_each_time_up_to_a_cap(
    db: Database, settings: Settings, queued: Callable[[int], list[int]]
) -> None:
    queued(1)
    [eid] = evaluation_ids(db)
    base = timedelta(seconds=settings.dispatch_timeout_seconds)
    now = utcnow()
    assert dispatch_deadline(settings, now) == now + base
    waits = []
    for _ in range(6):
        with db.read() as session:
            deadline = session.get(Evaluation, eid).deadline_at  # type: ignore[union-attr]
        assert deadline is not None
        now = deadline + timedelta(seconds=1)
        with db.write() as session:
            report = janitor.sweep(session, settings, now=now)
        assert report.redispatched == [eid]
        with db.read() as session:
            row = session.get(Evaluation, eid)
            assert row is not None
            assert row.deadline_at is not None
            waits.append((row.deadline_at - now) / base)
    assert waits == [2, 4, 8, 8, 8, 8]
    assert REDISPATCH_BACKOFF_CAP == 8


# ------------------------------------------------------------------------------ lbd worker


def test_worker_task_claims_conditionally_and_stands_aside_while_draining(
    settings: Settings, db: Database, queued: Callable[[int], list[int]]
) -> None:
    queued(2)
    first, second = evaluation_ids(db)
    process = CeleryWorker(settings, tracks="chem")
    try:
        task = process.app.tasks[TASK]
        process.worker.register()
        assert task(first) == "recorded"
        assert task(first) == "not_claimed"  # a duplicate or stale message does nothing
        process.worker.stopping.set()
        with pytest.raises(Reject):
            task(second)  # draining: the message goes back for another worker
        with db.read() as session:
            rows = {e.id: e for e in session.scalars(select(Evaluation))}
        assert rows[first].state is EvaluationState.DONE
        assert rows[first].verdict == "scored"
        assert rows[second].state is EvaluationState.QUEUED
        assert rows[second].attempts == 0
        assert process.queues == ["lbd.chem"]
    finally:
        process.dispatcher.app.close()
        process.app.close()
        process.db.dispose()


def test_an_idle_worker_takes_rows_left_unclaimed_past_their_redispatch_from_the_database(
    settings: Settings, db: Database, queued: Callable[[int], list[int]]
) -> None:
    queued(2)
    first, second = evaluation_ids(db)
    stale = utcnow() - timedelta(seconds=3 * settings.dispatch_timeout_seconds)

    def age(eid: int) -> None:
        with db.write() as session:
            session.execute(update(Evaluation).where(Evaluation.id == eid).values(queued_at=stale))

    def state(eid: int) -> EvaluationState:
        with db.read() as session:
            row = session.get(Evaluation, eid)
            assert row is not None
            return row.state

    process = CeleryWorker(settings, tracks="chem")
    try:
        process.worker.register()
        assert process.take_overdue() is None  # both rows are fresh: messages will bring them
        age(first)
        assert process.take_overdue() is Recorded.RECORDED
        assert (state(first), state(second)) == (EvaluationState.DONE, EvaluationState.QUEUED)
        age(second)
        with process._evaluating:  # busy with a message's evaluation: not idle
            assert process.take_overdue() is None
        process.worker.stopping.set()  # draining: takes nothing new
        assert process.take_overdue() is None
        process.worker.stopping.clear()
        assert process.take_overdue() is Recorded.RECORDED
        assert state(second) is EvaluationState.DONE
    finally:
        process.dispatcher.app.close()
        process.app.close()
        process.db.dispose()


def test_worker_refuses_an_unmigrated_database(tmp_path: Path) -> None:
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'empty.sqlite3'}", data_dir=tmp_path)
    with pytest.raises(WorkerSetupError, match="lbd admin migrate"):
        CeleryWorker(settings)


def test_worker_tracks() -> None:
    docker = Capabilities("docker", None)
    none = Capabilities(None, "no Docker engine answers")
    assert resolve_tracks("auto", docker) == (docker, ("chem", "robo"))
    assert resolve_tracks("auto", none) == (none, ("chem",))
    caps, tracks = resolve_tracks("chem", docker)
    assert (caps.robo_runner, caps.tracks, tracks) == (None, ("chem",), ("chem",))
    assert resolve_tracks("robo", docker)[1] == ("robo",)
    with pytest.raises(WorkerSetupError, match="cannot take robo: no Docker"):
        resolve_tracks("robo,chem", none)
    with pytest.raises(WorkerSetupError, match="unknown tracks"):
        resolve_tracks("chem,golf", docker)
