"""The worker side of ``LBD_QUEUE=celery`` (``lbd worker``): a Celery worker whose one task is
``Worker.process(evaluation_id)``.

One evaluation at a time per process (Celery's ``solo`` pool, the task runs in the main thread
next to the heartbeat thread), so ``kill -9`` of the process loses exactly one evaluation, which
the janitor requeues when its lease lapses. Scale with more processes or machines; ROBO episodes
of one evaluation run in parallel with ``LBD_ROBO_JOBS``.

Messages are hints (see :mod:`server.queue.celery_app`): the task claims the row conditionally,
so a duplicate or stale message (the evaluation already runs elsewhere, is done, or was
cancelled) does nothing and is acknowledged.

Messages can also stop arriving while rows wait: a Celery worker whose acknowledgement failed
during a Redis outage may never consume again (seen here with Celery 5.7, and reported upstream as
celery/celery#9054 and its kin), so the janitor's re-dispatches reach nobody. An idle ``lbd
worker`` therefore also looks in the database, every ``LBD_POLL_SECONDS``: a queued row of its
tracks left unclaimed for twice ``LBD_DISPATCH_TIMEOUT_SECONDS`` (the janitor has re-sent it at
least once) is claimed directly, one at a time, under the same conditional claim as a message.

Draining (warm shutdown, ``SIGTERM``, what ``docker stop`` sends): Celery stops taking messages
and waits for the current task; the evaluation may run ``LBD_DRAIN_SECONDS`` longer, after which
it is stopped and handed back to the queue (its attempt not counted) and dispatched again, the
task returns, its message is acknowledged and the process exits. ``SIGQUIT`` (cold shutdown)
hands the evaluation back at once. Set ``docker stop``'s grace period above the drain time plus
a few seconds for the hand-back (the compose file's ``stop_grace_period``).
"""

from __future__ import annotations

import logging
import os
import socket
import threading
from collections.abc import Sequence
from datetime import datetime, timedelta
from typing import Any

from celery import Celery, signals
from celery.exceptions import Reject
from sqlalchemy import select

from server.db.base import utcnow
from server.db.engine import Database
from server.db.migrate import current_revision, head_revision
from server.db.models import Evaluation, EvaluationState
from server.queue.capabilities import Capabilities, detect, requested_tracks
from server.queue.celery_app import TASK, make_celery, queue_name
from server.queue.celery_dispatch import CeleryDispatcher
from server.queue.recording import Recorded
from server.queue.worker import Worker
from server.settings import Settings
from simulators.names import TRACKS

log = logging.getLogger(__name__)


class WorkerSetupError(RuntimeError):
    """The worker cannot start as configured (message for the operator)."""


def resolve_tracks(setting: str, caps: Capabilities) -> tuple[Capabilities, tuple[str, ...]]:
    """Tracks this worker takes, and capabilities narrowed to them (what it claims)."""
    wanted = requested_tracks(setting)
    if wanted is None:
        return caps, caps.tracks
    unknown = [t for t in wanted if t not in TRACKS]
    if unknown:
        raise WorkerSetupError(f"unknown tracks {unknown}; choose among {list(TRACKS)}")
    if "robo" in wanted and caps.robo_runner is None:
        raise WorkerSetupError(f"this worker cannot take robo: {caps.robo_problem}")
    if "robo" not in wanted:
        caps = Capabilities(robo_runner=None, robo_problem="this worker takes chem only")
    return caps, tuple(t for t in TRACKS if t in wanted)


class CeleryWorker:
    """One ``lbd worker`` process: the database Worker, its dispatcher, and the Celery app."""

    def __init__(self, settings: Settings, *, tracks: str | None = None) -> None:
        self.settings = settings
        self.db = Database(settings.resolved_database_url())
        current, head = current_revision(self.db.engine), head_revision()
        if current != head:
            self.db.dispose()
            raise WorkerSetupError(
                f"the database schema is at revision {current}, this worker needs {head}: "
                "run `lbd admin migrate` (or start `lbd serve`) first"
            )
        caps = detect(settings)
        self.capabilities, self.tracks = resolve_tracks(
            tracks if tracks is not None else settings.worker_tracks, caps
        )
        if not self.tracks:
            raise WorkerSetupError("this worker would take no track")
        self.node = f"lbd-{os.getpid()}@{socket.gethostname()}"
        self.dispatcher = CeleryDispatcher(settings, self.db)
        self.worker = Worker(
            self.db, settings, self.capabilities, dispatcher=self.dispatcher, tracks=self.tracks
        )
        self.app = make_celery(settings)
        self._drain_timer: threading.Timer | None = None
        #: held while an evaluation runs: by the Celery task or by the database fallback
        self._evaluating = threading.Lock()
        self._fallback_stop = threading.Event()
        self._fallback: threading.Thread | None = None
        self._register_task(self.app)

    @property
    def queues(self) -> list[str]:
        return [queue_name(t) for t in self.tracks]

    def _register_task(self, app: Celery) -> None:
        worker = self.worker
        evaluating = self._evaluating

        @app.task(name=TASK, shared=False, acks_late=True, ignore_result=True)  # type: ignore[untyped-decorator]
        def evaluate(evaluation_id: int) -> str:
            while True:  # the database fallback may be evaluating: one at a time
                if worker.stopping.is_set():  # draining: leave the message for another worker
                    raise Reject("worker is shutting down", requeue=True)
                if evaluating.acquire(timeout=1.0):
                    break
            try:
                result = worker.process(int(evaluation_id))
            finally:
                evaluating.release()
            return result.value if result is not None else "not_claimed"

    # ---------------------------------------------------------------- database fallback

    def overdue(self, now: datetime) -> bool:
        """Is a queued row of this worker's tracks unclaimed for two dispatch timeouts?"""
        waited = timedelta(seconds=2 * self.settings.dispatch_timeout_seconds)
        with self.db.read() as session:
            found = session.scalar(
                select(Evaluation.id)
                .where(
                    Evaluation.state == EvaluationState.QUEUED,
                    Evaluation.track.in_(self.tracks),
                    Evaluation.queued_at < now - waited,
                )
                .limit(1)
            )
        return found is not None

    def take_overdue(self, now: datetime | None = None) -> Recorded | None:
        """If idle and messages are not arriving, claim the next queued row and evaluate it."""
        if self.worker.stopping.is_set() or not self.overdue(now or utcnow()):
            return None
        if not self._evaluating.acquire(blocking=False):
            return None  # busy with a message: not idle
        try:
            if self.worker.stopping.is_set():
                return None
            result = self.worker.process()
        finally:
            self._evaluating.release()
        if result is not None:
            log.warning(
                "an evaluation waited unclaimed past its re-dispatch (broker trouble?): "
                "taken from the database (%s)",
                result,
            )
        return result

    def _fallback_loop(self) -> None:
        while not self._fallback_stop.wait(self.settings.poll_seconds):
            try:
                self.take_overdue()
            except Exception:
                log.exception("database fallback failed")

    # ---------------------------------------------------------------- shutdown

    def _on_shutting_down(self, sig: Any = None, how: Any = None, **_: Any) -> None:
        current = self.worker.current_evaluation_id
        if how == "Cold" or self.settings.drain_seconds <= 0:
            log.warning("%s: handing the current evaluation back now", sig)
            self.worker.stopping.set()
            return
        if current is not None:
            log.warning(
                "%s: finishing evaluation %s, or handing it back in %.0f s",
                sig,
                current,
                self.settings.drain_seconds,
            )
        if self._drain_timer is None:
            self._drain_timer = threading.Timer(
                self.settings.drain_seconds, self.worker.stopping.set
            )
            self._drain_timer.daemon = True
            self._drain_timer.start()

    # ---------------------------------------------------------------- run

    def run(self, *, loglevel: str = "INFO", argv: Sequence[str] = ()) -> None:
        signals.worker_shutting_down.connect(self._on_shutting_down, weak=False)
        self.dispatcher.start()
        self.worker.start()
        self._fallback_stop.clear()
        self._fallback = threading.Thread(
            target=self._fallback_loop, name="lbd-db-fallback", daemon=True
        )
        self._fallback.start()
        log.info(
            "worker %s (%s) takes %s; ROBO runner: %s",
            self.worker.worker_id,
            self.node,
            ", ".join(self.tracks),
            self.capabilities.robo_runner or "none",
        )
        try:
            celery_worker = self.app.Worker(
                hostname=self.node,
                pool="solo",
                concurrency=1,
                queues=self.queues,
                loglevel=loglevel,
                without_gossip=True,
                without_mingle=True,
                without_heartbeat=True,
                prefetch_multiplier=1,
                optimization="fair",
            )
            celery_worker.start()
        finally:
            self._fallback_stop.set()
            if self._fallback is not None:  # an evaluation it runs drains like a task's
                self._fallback.join(self.settings.drain_seconds + 30)
            if self._drain_timer is not None:
                self._drain_timer.cancel()
            signals.worker_shutting_down.disconnect(self._on_shutting_down)
            self.worker.stop()
            if self._fallback is not None:
                self._fallback.join(60)
            self.dispatcher.stop()
            self.app.close()
            self.db.dispose()
