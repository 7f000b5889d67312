"""The body of an embedded worker process (started by :class:`server.queue.embedded.EmbeddedExecutor`).

It builds its own database engine (never shares the parent's connections), registers, then loops:
wait for a wake-up on the inbox (or the poll interval), claim and evaluate until the queue is
empty. It exits on a ``None`` message, on SIGTERM (after giving back an interrupted evaluation),
or when its parent process disappears.
"""

from __future__ import annotations

import logging
import os
import queue
import signal
from multiprocessing.queues import Queue
from typing import Any

from server.db.engine import Database
from server.queue.capabilities import Capabilities
from server.queue.worker import Worker
from server.settings import Settings

STOP = None


def main(
    settings_json: str, inbox: Queue[Any], worker_id: str, capabilities: dict[str, Any]
) -> None:
    logging.basicConfig(
        level=logging.INFO, format=f"%(asctime)s worker {worker_id} %(levelname)s %(message)s"
    )
    settings = Settings.model_validate_json(settings_json)
    caps = Capabilities(
        robo_runner=capabilities.get("robo_runner"), robo_problem=capabilities.get("robo_problem")
    )
    db = Database(settings.resolved_database_url())
    worker = Worker(db, settings, caps, worker_id=worker_id)
    parent = os.getppid()
    signal.signal(signal.SIGTERM, lambda *_: worker.stopping.set())
    signal.signal(signal.SIGINT, lambda *_: worker.stopping.set())

    def keep_going() -> bool:
        return os.getppid() == parent

    def wait(timeout: float) -> None:
        try:
            message = inbox.get(timeout=timeout)
        except queue.Empty:
            return
        except (EOFError, OSError):  # parent went away
            worker.stopping.set()
            return
        if message is STOP:
            worker.stopping.set()

    worker.start()
    try:
        worker.run(wait, keep_going=keep_going)
    finally:
        try:
            worker.stop()
        finally:
            db.dispose()
