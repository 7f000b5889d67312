"""Run the janitor sweep every ``janitor_seconds`` in a background thread of the serving process.

Started by ``lbd serve`` in every queue mode (the embedded executor and Celery workers alike rely
on it), in exactly one process of the service; it only talks to the database and the
dispatcher, never evaluates anything. Several janitors (several hosts) may run at once safely: a
sweep locks the rows it repairs.

A dispatcher that can tell when its broker lost every message (``broker_epoch()``: Redis's run id
changes when it restarts without persistence) makes the next sweep re-dispatch every queued row
at once instead of waiting for their dispatch deadlines.

The same thread deletes the browser sessions that can no longer be used (ended, expired, their
token revoked or their user deactivated: :func:`server.services.sessions.prune`) at its first
sweep and every :data:`~server.services.sessions.PRUNE_EVERY_S` after, in a transaction of
its own.
"""

from __future__ import annotations

import logging
import threading
import time

from server.db.base import utcnow
from server.db.engine import Database
from server.queue import clock, janitor
from server.queue.dispatch import Dispatcher
from server.services import sessions
from server.settings import Settings

log = logging.getLogger(__name__)


class JanitorLoop:
    def __init__(self, settings: Settings, db: Database, dispatcher: Dispatcher) -> None:
        self.settings = settings
        self.db = db
        self.dispatcher = dispatcher
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._epoch: str | None = None

    def _broker_epoch(self) -> str | None:
        probe = getattr(self.dispatcher, "broker_epoch", None)
        epoch: str | None = probe() if probe is not None else None
        return epoch

    def sweep_once(self) -> janitor.SweepReport:
        epoch = self._broker_epoch()  # None: no broker, or unreachable (nothing to learn now)
        restarted = epoch is not None and self._epoch is not None and epoch != self._epoch
        if restarted:
            log.warning("the broker restarted (run id %s): re-dispatching every queued row", epoch)
        with self.db.write() as session:
            report = janitor.sweep(
                session,
                self.settings,
                now=utcnow(),
                dispatcher=self.dispatcher,
                redispatch_all=restarted,
            )
        if epoch is not None:  # only once the sweep has committed
            self._epoch = epoch
        return report

    def prune_sessions(self) -> int:
        """Delete the browser sessions that can no longer be used; returns how many."""
        with self.db.write() as session:
            return sessions.prune(session, self.settings, utcnow())

    def _loop(self) -> None:
        prune_at = time.monotonic()
        while not self._stop.wait(self.settings.janitor_seconds):
            try:
                report = self.sweep_once()
                if report.changed:
                    log.info(
                        "janitor: requeued %s, failed %s, redispatched %s",
                        report.requeued,
                        report.failed,
                        report.redispatched,
                    )
            except Exception:
                log.exception("janitor sweep failed")
            if time.monotonic() >= prune_at:
                prune_at = time.monotonic() + sessions.PRUNE_EVERY_S
                try:
                    if pruned := self.prune_sessions():
                        log.info("janitor: deleted %d ended or expired browser sessions", pruned)
                except Exception:
                    log.exception("pruning browser sessions failed")

    def start(self) -> None:
        clock.warn_if_skewed(self.db, self.settings.lease_seconds, "janitor")
        self._thread = threading.Thread(target=self._loop, name="lbd-janitor", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
