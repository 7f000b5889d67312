"""Reruns, promotion and uploads racing on PostgreSQL (READ COMMITTED, real concurrent
transactions): a promoted result set must hold every active submission of its phase, whatever
the interleaving.

Each test holds one transaction open just before its commit (a thread inside ``db.write()``),
runs the other operation in a second thread until it has finished or waits on a lock
(``pg_stat_activity``), then lets the first commit. The phase row's lock (taken by the upload's
first statement, ``FOR KEY SHARE``, and by rerun creation and promotion, ``FOR UPDATE``) makes
the second one wait and then see what the first committed; without it the second one finished
without seeing it and the submission was missing from the set:

* a rerun created while an upload is uncommitted, and an upload while a rerun is uncommitted:
  the rerun holds the upload (it is in progress, so it follows new uploads);
* a promotion while an upload is uncommitted: the promoted set would have lacked the upload
  (silently: the upload went into the set that was official when it started); instead the
  promotion finds it missing and queues it into the set first;
* an upload while a promotion is uncommitted: the upload goes into the newly official set.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import pytest
from conftest import ChemFiles, accepted, run_queue
from fastapi.testclient import TestClient
from sqlalchemy import func, select, text
from tests_server_helpers import auth

from server.context import ServiceContext
from server.db.base import utcnow
from server.db.engine import Database
from server.db.models import Evaluation, Phase, User
from server.services import reruns, submissions
from server.services.audit import Actor
from server.settings import Settings
from tests.support.dispatch import RecordingDispatcher

pytestmark = pytest.mark.postgres

ORGANIZER = Actor("test:organizer")


@pytest.fixture(autouse=True)
def _postgres_only(db: Database) -> None:
    if db.dialect != "postgresql":
        pytest.skip("SQLite serialises write transactions: these interleavings cannot happen")


class Held:
    """``work(session)`` in a write transaction of its own thread, committed on :meth:`commit`."""

    def __init__(self, db: Database, work: Callable[[Any], Any]) -> None:
        self.ready, self._go = threading.Event(), threading.Event()
        self.result: Any = None
        self.error: BaseException | None = None

        def run() -> None:
            try:
                with db.write() as session:
                    self.result = work(session)
                    self.ready.set()
                    assert self._go.wait(60), "never told to commit"
            except BaseException as exc:
                self.error = exc
                self.ready.set()

        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()
        assert self.ready.wait(60)
        assert self.error is None, self.error

    def commit(self) -> Any:
        self._go.set()
        self.thread.join(60)
        assert self.error is None, self.error
        return self.result


@contextmanager
def concurrently(db: Database, work: Callable[[Any], Any]) -> Iterator[dict[str, Any]]:
    """Run ``work(session)`` in a write transaction in another thread; inside the block, it has
    either committed or is waiting on a lock; its result is in ``out["result"]`` afterwards."""
    out: dict[str, Any] = {}

    def run() -> None:
        try:
            with db.write() as session:
                out["result"] = work(session)
        except BaseException as exc:
            out["error"] = exc

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    waiting = (
        select(func.count())
        .select_from(text("pg_stat_activity"))
        .where(text("datname = current_database() AND wait_event_type = 'Lock'"))
    )
    monitor = Database(db.url)
    try:
        for _ in range(400):
            thread.join(0.05)
            if not thread.is_alive():
                break
            with monitor.read() as session:
                if session.scalar(waiting):
                    out["waited"] = True
                    break
        else:
            raise AssertionError("neither finished nor waiting on a lock after 20 s")
        yield out
    finally:
        thread.join(60)
        monitor.dispose()
    assert "error" not in out, out.get("error")


@pytest.fixture
def ctx(db: Database, settings: Settings) -> ServiceContext:
    return ServiceContext.build(settings, db=db, dispatcher=RecordingDispatcher())


@pytest.fixture
def phase_id(competition: dict[tuple[str, str], int]) -> int:
    return competition[("chem", "validation")]


def uploader(
    ctx: ServiceContext, phase_id: int, name: str, data: bytes
) -> Callable[[Any], submissions.Accepted]:
    """The accept transaction of an upload by user ``name`` (prepared first, outside it)."""
    with ctx.db.read() as session:
        user = session.scalars(select(User).where(User.name == name)).one()
        phase = session.get(Phase, phase_id)
        assert phase is not None
        prepared = submissions.prepare(
            session,
            ctx,
            phase,
            user_id=user.id,
            team_id=user.team_id,
            filename="s.csv",
            data=data,
            now=utcnow(),
        )
    actor = Actor(f"user:{user.id}:{name}", user_id=user.id)
    return lambda session: submissions.accept(session, ctx, prepared, actor)


def rerunner(ctx: ServiceContext, phase_id: int) -> Callable[[Any], int]:
    def work(session: Any) -> int:
        phase = session.get(Phase, phase_id)
        result_set, _ = reruns.create_rerun(
            session,
            ctx.settings,
            ctx.dispatcher,
            phase,
            submission_ids=None,
            name=None,
            note="",
            actor=ORGANIZER,
        )
        return int(result_set.id)

    return work


def promoter(ctx: ServiceContext, result_set_id: int) -> Callable[[Any], reruns.Promotion]:
    def work(session: Any) -> reruns.Promotion:
        result_set = reruns.get_result_set(session, result_set_id)
        return reruns.promote(session, ctx.settings, ctx.dispatcher, result_set, ORGANIZER)

    return work


def evaluated_in(db: Database, result_set_id: int) -> set[int]:
    with db.read() as session:
        return set(
            session.scalars(
                select(Evaluation.submission_id).where(Evaluation.result_set_id == result_set_id)
            )
        )


def official_missing(db: Database, phase_id: int) -> list[int]:
    """Active submissions of the phase that its official result set does not hold."""
    with db.read() as session:
        from server.services.visibility import official_result_set

        return reruns.missing(session, official_result_set(session, phase_id))


@pytest.fixture
def scored_phase(
    client: TestClient,
    db: Database,
    settings: Settings,
    phase_id: int,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> int:
    """The phase with one scored submission; the user ``racer`` (team Racers) uploads next."""
    first = make_user("first", "First")
    make_user("racer", "Racers")
    accepted(client, first, phase_id, chem_files.zero)
    run_queue(db, settings)
    return phase_id


def test_a_rerun_created_while_an_upload_commits_holds_it(
    db: Database, ctx: ServiceContext, scored_phase: int, chem_files: ChemFiles
) -> None:
    upload = Held(db, uploader(ctx, scored_phase, "racer", chem_files.ajoo))
    with concurrently(db, rerunner(ctx, scored_phase)) as rerun:
        upload.commit()
    accepted_upload: submissions.Accepted = upload.result
    assert accepted_upload.submission_id in evaluated_in(db, rerun["result"])
    assert rerun.get("waited"), "the rerun did not wait for the upload's transaction"


def test_an_upload_while_a_rerun_commits_is_evaluated_into_it(
    db: Database, ctx: ServiceContext, scored_phase: int, chem_files: ChemFiles
) -> None:
    rerun = Held(db, rerunner(ctx, scored_phase))
    with concurrently(db, uploader(ctx, scored_phase, "racer", chem_files.ajoo)) as upload:
        result_set_id = rerun.commit()
    assert upload["result"].submission_id in evaluated_in(db, result_set_id)
    assert upload.get("waited"), "the upload did not wait for the rerun's transaction"


def test_a_promotion_while_an_upload_commits_first_queues_the_upload_into_the_set(
    client: TestClient,
    db: Database,
    ctx: ServiceContext,
    settings: Settings,
    scored_phase: int,
    organizer: str,
    chem_files: ChemFiles,
) -> None:
    with db.write() as session:
        result_set_id = rerunner(ctx, scored_phase)(session)
    run_queue(db, settings)  # the rerun is finished: it no longer follows uploads
    upload = Held(db, uploader(ctx, scored_phase, "racer", chem_files.ajoo))
    with concurrently(db, promoter(ctx, result_set_id)) as promotion:
        upload.commit()
    sid = upload.result.submission_id
    assert official_missing(db, scored_phase) == []
    assert promotion["result"].missing == [sid]  # not promoted: the upload was queued into it
    assert promotion.get("waited"), "the promotion did not wait for the upload's transaction"
    assert sid in evaluated_in(db, result_set_id)
    run_queue(db, settings)
    promoted = client.post(f"/api/v1/result-sets/{result_set_id}/promote", headers=auth(organizer))
    assert promoted.status_code == 200, promoted.text
    assert official_missing(db, scored_phase) == []


def test_an_upload_while_a_promotion_commits_goes_into_the_promoted_set(
    db: Database, ctx: ServiceContext, settings: Settings, scored_phase: int, chem_files: ChemFiles
) -> None:
    with db.write() as session:
        result_set_id = rerunner(ctx, scored_phase)(session)
    run_queue(db, settings)
    promotion = Held(db, promoter(ctx, result_set_id))
    with concurrently(db, uploader(ctx, scored_phase, "racer", chem_files.ajoo)) as upload:
        assert promotion.commit().promoted
    assert official_missing(db, scored_phase) == []
    assert upload["result"].result_set_id == result_set_id
    assert upload.get("waited"), "the upload did not wait for the promotion's transaction"
