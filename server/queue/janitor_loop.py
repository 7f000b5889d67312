"""Run the janitor sweep every ``janitor_seconds`` in a background thread of the serving process.

Started by ``lbd serve`` in every queue mode (the embedded executor and Celery workers alike rely
on it); it only talks to the database and the dispatcher, never evaluates anything. Several
janitors (several API processes) may run at once: a sweep locks the rows it repairs.
"""

from __future__ import annotations

import logging
import threading

from server.db.base import utcnow
from server.db.engine import Database
from server.queue import janitor
from server.queue.dispatch import Dispatcher
from server.settings import Settings

log = logging.getLogger(__name__)


class JanitorLoop:
    def __init__(self, settings: Settings, db: Database, dispatcher: Dispatcher) -> None:
        self.settings = settings
        self.db = db
        self.dispatcher = dispatcher
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def sweep_once(self) -> janitor.SweepReport:
        with self.db.write() as session:
            return janitor.sweep(
                session, self.settings, now=utcnow(), dispatch=self.dispatcher.dispatch
            )

    def _loop(self) -> None:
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

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="lbd-janitor", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
