"""Queue mechanics: claims and leases, heartbeats, the janitor, exactly-once recording, refunds.

The evaluator here is a small fake (these tests are about the queue, not the numerics); the
submissions come through the real accept path.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable
from datetime import timedelta
from typing import Any

import pytest
from conftest import CHEM_ONLY, ChemFiles, accepted
from fastapi.testclient import TestClient
from sqlalchemy import func, select, update
from tests_server_helpers import auth

from sandbox.verdicts import Verdict
from server.db.base import utcnow
from server.db.engine import Database
from server.db.models import (
    AuditEvent,
    Evaluation,
    EvaluationState,
    Submission,
    SystemResult,
    WorkerRecord,
)
from server.evaluation.job import EvaluationJob
from server.evaluation.outcome import Outcome, SystemOutcome
from server.queue import janitor, leases, recording
from server.queue.recording import Recorded
from server.queue.worker import Worker
from server.settings import Settings
from tests.support.dispatch import RecordingDispatcher


def scored(value: float) -> Outcome:
    return Outcome(
        verdict=Verdict.SCORED,
        score=value,
        systems=(SystemOutcome(system="system_01", score=value),),
    )


@pytest.fixture
def queued(
    client: TestClient,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> Callable[[int], list[int]]:
    """Upload n CHEM files through the API; returns the evaluation ids (queued)."""
    token = make_user("qq", "Queue")

    def make(n: int = 1) -> list[int]:
        ids = []
        for _ in range(n):
            ids.append(
                accepted(client, token, competition[("chem", "validation")], chem_files.ajoo)["id"]
            )
        return ids

    return make


def evaluation(db: Database, submission_id: int) -> Evaluation:
    with db.read() as session:
        return session.scalars(
            select(Evaluation).where(Evaluation.submission_id == submission_id)
        ).one()


def claim(db: Database, settings: Settings, worker: str, now: Any = None) -> leases.Claim | None:
    with db.write() as session:
        return leases.claim(
            session, settings, worker_id=worker, tracks=("chem",), now=now or utcnow()
        )


def test_claim_takes_a_lease_and_nobody_else_gets_the_row(
    db: Database, settings: Settings, queued: Callable[[int], list[int]]
) -> None:
    [sid] = queued(1)
    got = claim(db, settings, "w1")
    assert got is not None
    assert got.attempt == 1
    row = evaluation(db, sid)
    assert (row.state, row.lease_owner, row.lease_token) == (
        EvaluationState.RUNNING,
        "w1",
        got.token,
    )
    assert row.lease_expires_at is not None
    assert row.lease_expires_at > utcnow()
    assert row.deadline_at is not None
    assert claim(db, settings, "w2") is None
    with db.write() as session:
        assert leases.renew(session, settings, got, now=utcnow(), progress=(3, 300))
    assert (evaluation(db, sid).progress_done, evaluation(db, sid).progress_total) == (3, 300)


def test_concurrent_claims_never_share_a_row(
    db: Database, settings: Settings, queued: Callable[[int], list[int]]
) -> None:
    queued(12)
    taken: list[int] = []
    lock = threading.Lock()

    def grab(name: str) -> None:
        while (got := claim(db, settings, name)) is not None:
            with lock:
                taken.append(got.evaluation_id)

    threads = [threading.Thread(target=grab, args=(f"w{i}",)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(taken) == 12
    assert len(set(taken)) == 12


def test_janitor_requeues_expired_leases_then_gives_up_with_worker_lost(
    client: TestClient,
    db: Database,
    settings: Settings,
    queued: Callable[[int], list[int]],
    organizer: str,
) -> None:
    [sid] = queued(1)
    dispatched = RecordingDispatcher()
    eid = evaluation(db, sid).id
    now = utcnow()
    for attempt in range(1, settings.max_attempts + 1):
        got = claim(db, settings, f"dead-{attempt}", now=now)
        assert got is not None
        assert got.attempt == attempt
        now += timedelta(seconds=settings.lease_seconds + 1)  # the worker died: no heartbeat
        with db.write() as session:
            report = janitor.sweep(session, settings, now=now, dispatcher=dispatched)
        if attempt < settings.max_attempts:
            assert report.requeued == [got.evaluation_id]
            assert evaluation(db, sid).state is EvaluationState.QUEUED
        else:
            assert report.failed == [got.evaluation_id]
    assert dispatched.dispatched == [eid] * (settings.max_attempts - 1)
    final = evaluation(db, sid)
    assert (final.state, final.verdict) == (EvaluationState.DONE, "platform_error")
    assert final.message is not None
    assert final.message.startswith("worker_lost")
    with db.read() as session:
        assert session.get(Submission, sid).charged is False  # type: ignore[union-attr]
    phase_id = final.phase_id
    assert client.get(f"/api/v1/phases/{phase_id}", headers=auth(organizer)).status_code == 200
    assert claim(db, settings, "late", now=now) is None


def test_a_dead_worker_s_evaluations_are_taken_back_at_once_and_only_its_own(
    db: Database, settings: Settings, queued: Callable[[int], list[int]]
) -> None:
    """What the embedded supervisor does when a worker process exits: no lease wait."""
    mine, theirs = queued(2)
    for worker in ("dead", "alive"):
        Worker(db, settings, CHEM_ONLY, worker_id=worker).register()
    lost = claim(db, settings, "dead")
    kept = claim(db, settings, "alive")
    assert lost is not None
    assert kept is not None
    dispatched = RecordingDispatcher()
    with db.write() as session:
        report = janitor.take_back(
            session, settings, "dead", now=utcnow(), dispatcher=dispatched, exitcode=-9
        )
    assert (report.requeued, report.failed) == ([lost.evaluation_id], [])
    assert dispatched.dispatched == [lost.evaluation_id]
    assert evaluation(db, mine).state is EvaluationState.QUEUED  # leases still had 30 s to run
    assert evaluation(db, theirs).state is EvaluationState.RUNNING
    with db.read() as session:
        event = session.scalars(
            select(AuditEvent).where(AuditEvent.action == "evaluation.requeued")
        ).one()
        stopped = {w.id: w.stopped_at is not None for w in session.scalars(select(WorkerRecord))}
    assert (event.details["why"], event.details["worker"], event.details["exitcode"]) == (
        "worker_exited",
        "dead",
        -9,
    )
    assert stopped == {"dead": True, "alive": False}
    # the last attempt lost this way fails as worker_lost, refunded, like a lapsed lease
    with db.write() as session:
        session.execute(update(Evaluation).values(attempts=settings.max_attempts))
    again = claim(db, settings, "dead-2")
    assert again is not None
    with db.write() as session:
        report = janitor.take_back(session, settings, "dead-2", now=utcnow())
    assert report.failed == [again.evaluation_id]
    final = evaluation(db, mine)
    assert (final.state, final.verdict) == (EvaluationState.DONE, "platform_error")
    with db.read() as session:
        assert session.get(Submission, mine).charged is False  # type: ignore[union-attr]


def test_a_late_result_from_a_lost_lease_is_discarded(
    db: Database, settings: Settings, queued: Callable[[int], list[int]]
) -> None:
    [sid] = queued(1)
    now = utcnow()
    first = claim(db, settings, "slow", now=now)
    assert first is not None
    later = now + timedelta(seconds=settings.lease_seconds + 5)
    with db.write() as session:
        janitor.sweep(session, settings, now=later)
    second = claim(db, settings, "fast", now=later)
    assert second is not None
    assert second.attempt == 2
    with db.write() as session:
        assert (
            recording.record(session, settings, second, scored(0.25), now=later)
            is Recorded.RECORDED
        )
    with db.write() as session:  # the first worker finally finishes
        assert (
            recording.record(session, settings, first, scored(0.99), now=later)
            is Recorded.DISCARDED
        )
    with db.write() as session:  # and a duplicate delivery of the winner changes nothing either
        assert (
            recording.record(session, settings, second, scored(0.5), now=later)
            is Recorded.DISCARDED
        )
    row = evaluation(db, sid)
    assert (row.score, row.lease_owner) == (0.25, "fast")
    with db.read() as session:
        n = session.scalar(
            select(func.count(SystemResult.id)).where(SystemResult.evaluation_id == row.id)
        )
        discarded = session.scalar(
            select(func.count(AuditEvent.id)).where(
                AuditEvent.action == "evaluation.late_result_discarded"
            )
        )
    assert (n, discarded) == (1, 2)


def test_platform_errors_are_retried_and_other_verdicts_are_final(
    db: Database, settings: Settings, queued: Callable[[int], list[int]]
) -> None:
    a, b = queued(2)
    calls: dict[int, int] = {}

    def flaky(job: EvaluationJob, progress: Any, should_stop: Any) -> Outcome:
        calls[job.submission_id] = calls.get(job.submission_id, 0) + 1
        if job.submission_id == a and calls[a] == 1:
            return Outcome.platform_error("docker hiccup")
        if job.submission_id == b:
            return Outcome(verdict=Verdict.RUNTIME_ERROR, message="boom")
        return scored(0.5)

    worker = Worker(db, settings, CHEM_ONLY, worker_id="w", evaluate=flaky)
    results = []
    while (r := worker.process()) is not None:
        results.append(r)
    assert sorted(map(str, results)) == ["recorded", "recorded", "requeued"]
    assert calls == {a: 2, b: 1}
    ra, rb = evaluation(db, a), evaluation(db, b)
    assert (ra.verdict, ra.score, ra.attempts) == ("scored", 0.5, 2)
    assert (rb.verdict, rb.score, rb.attempts) == ("runtime_error", None, 1)
    with db.read() as session:
        charged = [session.get(Submission, i).charged for i in (a, b)]  # type: ignore[union-attr]
    assert charged == [True, True]  # participant faults and successes cost quota


def test_evaluator_crash_is_a_platform_error_with_the_reason(
    db: Database, settings: Settings, queued: Callable[[int], list[int]]
) -> None:
    [sid] = queued(1)

    def crash(job: EvaluationJob, progress: Any, should_stop: Any) -> Outcome:
        raise RuntimeError("segfault-ish")

    worker = Worker(db, settings, CHEM_ONLY, worker_id="w", evaluate=crash)
    while worker.process() is not None:
        pass
    row = evaluation(db, sid)
    assert (row.verdict, row.attempts) == ("platform_error", settings.max_attempts)
    assert "segfault-ish" in (row.message or "")
    assert "RuntimeError" in row.provenance["traceback"]


def test_heartbeat_writes_progress_and_cancel_stops_the_evaluation(
    client: TestClient,
    db: Database,
    settings: Settings,
    queued: Callable[[int], list[int]],
    organizer: str,
) -> None:
    [sid] = queued(1)
    started = threading.Event()
    stopped = threading.Event()

    def long_running(job: EvaluationJob, progress: Any, should_stop: Any) -> Outcome:
        progress(5, 10)
        started.set()
        deadline = time.monotonic() + 30
        while not should_stop() and time.monotonic() < deadline:
            time.sleep(0.02)
        stopped.set()
        return scored(0.1)

    worker = Worker(db, settings, CHEM_ONLY, worker_id="hb", evaluate=long_running)
    worker.register()
    worker.start_heartbeat()
    result: list[Any] = []
    thread = threading.Thread(target=lambda: result.append(worker.process()))
    thread.start()
    try:
        assert started.wait(10)
        for _ in range(200):  # the heartbeat thread stores progress
            if evaluation(db, sid).progress_done == 5:
                break
            time.sleep(0.05)
        row = evaluation(db, sid)
        assert (row.progress_done, row.progress_total) == (5, 10)
        cancelled = client.post(
            f"/api/v1/submissions/{sid}/cancel", json={}, headers=auth(organizer)
        )
        assert cancelled.status_code == 200
        assert stopped.wait(10)  # the lost lease told the evaluation to stop
        thread.join(10)
    finally:
        worker.stop_heartbeat()
    assert result == [Recorded.DISCARDED]
    assert evaluation(db, sid).state is EvaluationState.CANCELLED
    queue = client.get("/api/v1/admin/queue", headers=auth(organizer)).json()
    assert [w["id"] for w in queue["workers"]] == ["hb"]


def test_shutdown_gives_an_interrupted_evaluation_back(
    db: Database, settings: Settings, queued: Callable[[int], list[int]]
) -> None:
    [sid] = queued(1)
    worker: Worker

    def interrupted(job: EvaluationJob, progress: Any, should_stop: Any) -> Outcome:
        worker.stopping.set()  # SIGTERM arrives mid-evaluation
        return Outcome.platform_error("stopped")

    worker = Worker(db, settings, CHEM_ONLY, worker_id="w", evaluate=interrupted)
    assert worker.process() is Recorded.REQUEUED
    row = evaluation(db, sid)
    assert (row.state, row.attempts, row.lease_owner) == (EvaluationState.QUEUED, 0, None)


def test_janitor_redispatches_lost_messages_and_fails_rows_nobody_takes(
    db: Database, settings: Settings, queued: Callable[[int], list[int]]
) -> None:
    a, b = queued(2)
    dispatched = RecordingDispatcher()
    soon = utcnow() + timedelta(seconds=settings.dispatch_timeout_seconds + 1)
    with db.write() as session:
        report = janitor.sweep(session, settings, now=soon, dispatcher=dispatched)
    ids = [evaluation(db, a).id, evaluation(db, b).id]
    assert report.redispatched == ids
    assert dispatched.dispatched == ids  # after the commit
    assert evaluation(db, a).dispatches == 1
    with db.write() as session:  # deadlines were moved: nothing to do right after
        assert not janitor.sweep(session, settings, now=soon).changed
    much_later = utcnow() + timedelta(seconds=settings.queue_timeout_seconds + 10)
    with db.write() as session:
        report = janitor.sweep(session, settings, now=much_later)
    assert sorted(report.failed) == sorted(ids)
    row = evaluation(db, a)
    assert row.verdict == "platform_error"
    assert (row.message or "").startswith("no_worker")


def test_a_run_past_its_deadline_is_taken_back_even_while_its_worker_heartbeats(
    db: Database, settings: Settings, queued: Callable[[int], list[int]]
) -> None:
    [sid] = queued(1)
    now = utcnow()
    hung = claim(db, settings, "hung", now=now)
    assert hung is not None
    deadline = evaluation(db, sid).deadline_at
    assert deadline is not None
    assert deadline - now == timedelta(seconds=settings.chem_run_timeout_seconds)
    # the worker's heartbeat thread is alive, its evaluation never ends
    beat = deadline - timedelta(seconds=1)
    with db.write() as session:
        assert leases.renew(session, settings, hung, now=beat)
    with db.write() as session:
        assert not janitor.sweep(session, settings, now=beat).changed  # not yet
    after = deadline + timedelta(seconds=1)
    with db.write() as session:
        report = janitor.sweep(session, settings, now=after)
    row = evaluation(db, sid)
    assert report.requeued == [row.id]
    assert (row.state, row.lease_owner) == (EvaluationState.QUEUED, None)
    with db.read() as session:
        why = session.scalars(
            select(AuditEvent.details).where(AuditEvent.action == "evaluation.requeued")
        ).one()
    assert (why["why"], why["worker"]) == ("run_deadline_passed", "hung")
    with db.write() as session:  # its next heartbeat learns the lease is gone
        assert not leases.renew(session, settings, hung, now=after)
    with db.write() as session:
        assert recording.record(session, settings, hung, scored(0.5), now=after) is (
            Recorded.DISCARDED
        )


def test_a_robo_run_deadline_covers_the_phase_budget(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
) -> None:
    token = make_user("r", "R")
    phase = competition[("robo", "final")]
    created = accepted(client, token, phase, b"class controller:\n    pass\n", "controller.py")
    total = client.get(f"/api/v1/phases/{phase}").json()["budgets"]["total_s"]
    now = utcnow()
    with db.write() as session:
        got = leases.claim(session, settings, worker_id="w", tracks=("robo",), now=now)
    assert got is not None
    deadline = evaluation(db, created["id"]).deadline_at
    assert deadline is not None
    assert deadline - now > timedelta(seconds=total)  # the controller may use all its budget
    assert deadline - now < timedelta(seconds=2 * total + settings.robo_run_slack_seconds)


def test_a_heartbeat_meeting_the_recording_transaction_does_not_deadlock(
    db: Database, settings: Settings, queued: Callable[[int], list[int]]
) -> None:
    if db.engine.dialect.name == "sqlite":
        pytest.skip("SQLite serialises writers: there is no lock order to get wrong")
    from server.db.models import WorkerRecord
    from server.queue.worker import _Current

    queued(1)
    worker = Worker(db, settings, CHEM_ONLY, worker_id="w")
    worker.register()
    got = claim(db, settings, "w")
    assert got is not None
    worker._current = _Current(claim=got, lost=threading.Event())
    locked, errors = threading.Event(), []

    def recording_like() -> None:  # the order Worker.process records in: evaluation, worker row
        try:
            with db.write() as session:
                session.execute(
                    update(Evaluation)
                    .where(Evaluation.id == got.evaluation_id)
                    .values(progress_done=1)
                )
                locked.set()
                time.sleep(0.5)  # let the heartbeat reach its first lock and wait
                session.execute(
                    update(WorkerRecord)
                    .where(WorkerRecord.id == "w")
                    .values(evaluations_done=WorkerRecord.evaluations_done + 1)
                )
        except Exception as exc:
            errors.append(exc)

    recorder = threading.Thread(target=recording_like)
    recorder.start()
    assert locked.wait(10)
    try:
        worker.beat()
    except Exception as exc:
        errors.append(exc)
    recorder.join(30)
    assert errors == []
    with db.read() as session:
        record = session.get(WorkerRecord, "w")
        assert record is not None
        assert (record.evaluations_done, record.current_evaluation_id) == (1, got.evaluation_id)


def test_a_worker_whose_renewals_cannot_reach_the_database_stops_and_records_nothing(
    db: Database, settings: Settings, queued: Callable[[int], list[int]]
) -> None:
    """The database stalls the heartbeat (another transaction holds the locks it needs): the
    evaluation stops once the lease lapses by the worker's clock, nothing is recorded, the renewal
    that gets through afterwards is rolled back, and the janitor hands the evaluation on."""
    [sid] = queued(1)
    short = settings.model_copy(update={"lease_seconds": 1.5, "heartbeat_seconds": 0.2})
    started, stopped = threading.Event(), threading.Event()
    seen: dict[str, Any] = {}

    def until_stopped(job: EvaluationJob, progress: Any, should_stop: Any) -> Outcome:
        started.set()
        deadline = time.monotonic() + 60
        while not should_stop() and time.monotonic() < deadline:
            time.sleep(0.02)
        seen["stopped_at"] = utcnow()
        stopped.set()
        return Outcome.platform_error("cancelled: the evaluation was stopped")

    worker = Worker(db, short, CHEM_ONLY, worker_id="stalled", evaluate=until_stopped)
    worker.register()
    worker.start_heartbeat()
    result: list[Any] = []
    thread = threading.Thread(target=lambda: result.append(worker.process()))
    blocker = Database(db.url)
    try:
        thread.start()
        assert started.wait(10)
        time.sleep(0.5)  # a few renewals go through
        eid = evaluation(db, sid).id
        with blocker.write() as session:  # SQLite: the write lock; PostgreSQL: the row's lock
            locked = session.scalars(
                select(Evaluation).where(Evaluation.id == eid).with_for_update()
            ).one()
            expires = locked.lease_expires_at
            assert expires is not None
            assert stopped.wait(10), "the evaluation ran on after its lease lapsed"
            assert seen["stopped_at"] >= expires - timedelta(seconds=0.5)  # not before it lapsed
            thread.join(10)
            assert result == [Recorded.DISCARDED]  # recorded nothing: that needs the database
        time.sleep(1.0)  # the stalled renewal gets through now, and must change nothing
        row = evaluation(db, sid)
        assert (row.state, row.lease_owner, row.lease_expires_at) == (
            EvaluationState.RUNNING,
            "stalled",
            expires,
        )
    finally:
        worker.stop_heartbeat()
        thread.join(10)
        blocker.dispose()
    with db.write() as session:
        report = janitor.sweep(session, short, now=utcnow())
    assert report.requeued == [row.id]
    done = Worker(db, short, CHEM_ONLY, worker_id="next", evaluate=lambda *_: scored(0.25))
    assert done.process() is Recorded.RECORDED
    with db.read() as session:
        actions = session.scalars(
            select(AuditEvent.action)
            .where(AuditEvent.subject == f"evaluation:{row.id}")
            .order_by(AuditEvent.id)
        ).all()
        why = session.scalars(
            select(AuditEvent.details).where(AuditEvent.action == "evaluation.requeued")
        ).one()
    assert actions == [
        "evaluation.claimed",
        "evaluation.requeued",
        "evaluation.claimed",
        "evaluation.finished",
    ]
    assert why["why"] == "lease_expired"
    assert evaluation(db, sid).score == 0.25


def test_a_lease_shorter_than_two_heartbeats_is_refused() -> None:
    from server.settings import SettingsError, load_settings

    with pytest.raises(SettingsError) as refused:
        load_settings(lease_seconds=3.0, heartbeat_seconds=2.0)
    assert "LBD_LEASE_SECONDS=3 must be at least twice LBD_HEARTBEAT_SECONDS=2" in str(
        refused.value
    )
    assert load_settings(lease_seconds=4.0, heartbeat_seconds=2.0).lease_seconds == 4.0


def test_a_worker_measures_its_clock_against_the_database_and_warns_when_off(
    db: Database, caplog: pytest.LogCaptureFixture
) -> None:
    from server.queue import clock

    offset = clock.offset_seconds(db)
    if db.dialect == "sqlite":
        assert offset is None  # the database's clock is this host's
        return
    assert offset is not None
    assert abs(offset) < 5  # the test's PostgreSQL runs on this machine
    with caplog.at_level("WARNING", logger="server.queue.clock"):
        assert clock.warn_if_skewed(db, 600.0, "worker w") is not None
        assert caplog.records == []
        clock.warn_if_skewed(db, 0.0, "worker w")  # any offset at all is too much for that
    [warning] = caplog.records
    assert "worker w: this host's clock is" in warning.getMessage()
    assert "NTP" in warning.getMessage()


def test_heartbeats_keep_their_rate_when_one_round_trip_is_slow(
    db: Database, settings: Settings
) -> None:
    """Beats start every interval from the start of the previous one: a beat slower than the
    interval is followed by the next at once, not a whole interval after it returned."""
    interval = 0.3
    worker = Worker(
        db, settings.model_copy(update={"heartbeat_seconds": interval}), CHEM_ONLY, worker_id="w"
    )
    starts: list[float] = []
    slow = {2: 1.0}  # the third beat's round trip takes 1 s

    def beat() -> None:
        starts.append(time.monotonic())
        time.sleep(slow.get(len(starts) - 1, 0.0))

    worker.beat = beat  # type: ignore[method-assign]
    worker.start_heartbeat()
    try:
        deadline = time.monotonic() + 30
        while len(starts) < 6 and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        worker.stop_heartbeat()
    assert len(starts) >= 6
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    assert gaps[2] == pytest.approx(1.0, abs=0.25)  # the slow beat, then the next at once
    assert gaps[2] < 1.0 + interval - 0.05
    assert all(gap >= interval - 0.02 for gap in gaps)  # never faster than the interval
