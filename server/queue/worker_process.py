"""The body of an embedded worker process (started by :class:`server.queue.embedded.EmbeddedExecutor`).

It builds its own database engine (never shares the parent's connections), registers, then loops:
wait for a wake-up on its inbox (or the poll interval), claim and evaluate until the queue is
empty. It exits on a :data:`STOP` message or end of file on the inbox, on SIGTERM (after giving
back an interrupted evaluation), or when its parent process disappears.

The inbox is the read end of a pipe of this process's own: no lock is shared with the other
workers, so a worker killed with SIGKILL while it waits leaves nothing held that the others (or
its successor) would wait for.
"""

from __future__ import annotations

import logging
import os
import signal
from multiprocessing.connection import Connection
from typing import Any

from server.db.engine import Database
from server.queue.capabilities import Capabilities
from server.queue.worker import Worker
from server.settings import Settings

#: the message that asks a worker to finish (any other message is a wake-up)
STOP = b"stop"
WAKE = b"w"


def wait_for_wakeup(inbox: Connection, timeout: float) -> bool:
    """Wait up to ``timeout`` for wake-ups and take every one that is there; False when the
    worker must stop (a STOP message, or the parent closed the pipe or went away)."""
    try:
        if not inbox.poll(timeout):
            return True
        while True:
            if inbox.recv_bytes() == STOP:
                return False
            if not inbox.poll(0):
                return True
    except (EOFError, OSError):
        return False


def main(
    settings_json: str, inbox: Connection, worker_id: str, capabilities: dict[str, Any]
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
        if not wait_for_wakeup(inbox, timeout):
            worker.stopping.set()

    worker.start()
    try:
        worker.run(wait, keep_going=keep_going)
    finally:
        try:
            worker.stop()
        finally:
            db.dispose()
