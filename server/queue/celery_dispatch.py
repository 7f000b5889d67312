"""Dispatching to Celery over Redis, from ``lbd serve`` (queue=celery) and from ``lbd worker``.

``dispatch`` only appends to an in-process queue and returns: requests never wait for Redis. One
background thread publishes the messages (one ``lbd.evaluate`` task per evaluation id, to the
queue of its track). If Redis is unreachable, the ids are kept (bounded) and published again
once it answers; a process that dies with unpublished ids loses nothing either, because the rows
are queued in the database and the janitor re-dispatches them at their dispatch deadline.

:meth:`broker_epoch` is Redis's ``run_id``: it changes when the server restarts, which (without
persistence) means every message was lost; the janitor then re-dispatches every queued row.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import select

from server.db.engine import Database
from server.db.models import Evaluation
from server.queue.celery_app import TASK, make_celery, queue_name
from server.settings import Settings
from simulators.names import TRACKS

log = logging.getLogger(__name__)

#: ids kept for a later attempt while Redis is unreachable (beyond that the janitor recovers them)
MAX_PENDING = 100_000
RETRY_SECONDS = 2.0


@dataclass(frozen=True)
class _Send:
    ids: tuple[int, ...]
    track: str | None


@dataclass(frozen=True)
class _Flush:
    done: threading.Event


_Item = _Send | _Flush | None  # None: stop


class CeleryDispatcher:
    def __init__(self, settings: Settings, db: Database | None = None) -> None:
        self.settings = settings
        self.db = db
        self.app = make_celery(settings, producer=True)
        self._inbox: queue.SimpleQueue[_Item] = queue.SimpleQueue()
        self._pending: dict[int, str] = {}  # id -> track, not yet published
        self._thread: threading.Thread | None = None
        self._redis: Any = None
        self.published = 0
        self.failures = 0

    # ---------------------------------------------------------------- the Dispatcher protocol

    def dispatch(self, evaluation_ids: Sequence[int], track: str | None = None) -> None:
        if evaluation_ids:
            self._inbox.put(_Send(tuple(int(i) for i in evaluation_ids), track))

    # ---------------------------------------------------------------- lifecycle

    def start(self) -> CeleryDispatcher:
        self._thread = threading.Thread(target=self._run, name="lbd-dispatch", daemon=True)
        self._thread.start()
        return self

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until everything dispatched so far was handed to the broker (or failed once)."""
        done = threading.Event()
        self._inbox.put(_Flush(done))
        return done.wait(timeout)

    def stop(self, timeout: float = 10.0) -> None:
        """Publish what is waiting (up to ``timeout``), then stop the thread."""
        if self._thread is not None:
            self._inbox.put(None)
            self._thread.join(timeout)
            self._thread = None
        if self._pending:
            log.warning(
                "%d evaluations not dispatched at exit; the janitor will", len(self._pending)
            )
        self.app.close()

    @property
    def pending(self) -> int:
        return len(self._pending)

    # ---------------------------------------------------------------- the publishing thread

    def _tracks_of(self, ids: Sequence[int]) -> dict[int, str]:
        if self.db is None:
            return dict.fromkeys(ids, "chem")
        with self.db.read() as session:
            rows = session.execute(
                select(Evaluation.id, Evaluation.track).where(Evaluation.id.in_(list(ids)))
            ).all()
        return {row[0]: row[1] for row in rows}

    def _publish(self) -> None:
        while self._pending:
            eid, track = next(iter(self._pending.items()))
            try:
                self.app.send_task(
                    TASK,
                    args=[eid],
                    queue=queue_name(track if track in TRACKS else "chem"),
                    retry=False,
                )
            except Exception as exc:
                self.failures += 1
                log.warning(
                    "cannot publish to the broker (%s: %s); %d evaluations wait",
                    type(exc).__name__,
                    exc,
                    len(self._pending),
                )
                while len(self._pending) > MAX_PENDING:
                    self._pending.pop(next(iter(self._pending)))
                return
            del self._pending[eid]
            self.published += 1

    def _handle(self, item: _Item) -> bool:
        """Act on one inbox item; False means stop."""
        if item is None:
            return False
        if isinstance(item, _Flush):
            self._publish()
            item.done.set()
        elif item.track is None:
            self._pending.update(self._tracks_of(item.ids))
        else:
            self._pending.update(dict.fromkeys(item.ids, item.track))
        return True

    def _run(self) -> None:
        running = True
        while running:
            try:
                # while ids wait for an unreachable broker, retry every RETRY_SECONDS
                item = self._inbox.get(timeout=RETRY_SECONDS if self._pending else None)
                running = self._handle(item)
                while running:  # drain what else arrived, then publish in one go
                    try:
                        running = self._handle(self._inbox.get_nowait())
                    except queue.Empty:
                        break
            except queue.Empty:
                pass
            except Exception:  # never let the thread die: the janitor is the backstop anyway
                log.exception("dispatcher error")
                time.sleep(RETRY_SECONDS)
            self._publish()

    # ---------------------------------------------------------------- broker restarts

    def broker_epoch(self) -> str | None:
        """Redis's run id (changes on restart), or None when Redis does not answer."""
        try:
            if self._redis is None:
                import redis

                self._redis = redis.Redis.from_url(
                    self.settings.redis_url, socket_timeout=2, socket_connect_timeout=2
                )
            info = self._redis.info("server")
        except Exception as exc:
            log.debug("broker epoch unknown: %s", exc)
            self._redis = None
            return None
        run_id = info.get("run_id")
        return str(run_id) if run_id else None
