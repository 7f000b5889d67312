"""The embedded executor of ``lbd serve``: evaluation worker processes on this machine.

Evaluations never run in the API's event loop or thread pool: they run in ``workers`` separate
processes (``spawn``), each with its own database connections. Each process has an inbox of its
own (a pipe, written without blocking, never a lock shared between processes), and dispatching
wakes every idle one; which one claims does not matter, every worker claims the next queued row by
priority, and a wake-up that finds nothing is cheap. (The janitor runs beside it, see
:mod:`server.queue.janitor_loop`.)

A supervisor thread waits on the processes: the moment one exits (a crash, an OOM kill,
``kill -9``) the evaluations it was running go back to the queue at once
(:func:`server.queue.janitor.take_back`), without waiting for their leases to lapse, and the
process is started again (after ``janitor_seconds`` if it died young, so a worker that cannot
start does not spin).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import socket
import threading
import time
from collections.abc import Sequence
from multiprocessing.connection import Connection
from multiprocessing.connection import wait as wait_for_exit
from multiprocessing.context import SpawnProcess
from typing import Any

from server.db.base import utcnow
from server.db.engine import Database
from server.queue import janitor, worker_process
from server.queue.capabilities import Capabilities
from server.settings import Settings

log = logging.getLogger(__name__)

#: a worker that dies younger than this is restarted only after ``janitor_seconds``
YOUNG_DEATH_S = 10.0


class _Slot:
    """One worker process, its inbox's write end and its worker id."""

    def __init__(self, proc: SpawnProcess, inbox: Connection, worker_id: str) -> None:
        self.proc = proc
        self.inbox = inbox
        self.worker_id = worker_id
        self.started = time.monotonic()
        self.restart_at: float | None = None  # set once the process is gone

    def wake(self, message: bytes = worker_process.WAKE) -> None:
        try:
            self.inbox.send_bytes(message)
        except BlockingIOError:
            pass  # its pipe is full of wake-ups already
        except (OSError, ValueError):
            pass  # the process is gone (the supervisor sees to it) or the pipe is closed

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.inbox.close()


class EmbeddedExecutor:
    """Worker processes plus a supervisor thread; also the app's dispatcher."""

    def __init__(
        self,
        settings: Settings,
        db: Database,
        capabilities: Capabilities,
        *,
        workers: int | None = None,
    ) -> None:
        self.settings = settings
        self.db = db
        self.capabilities = capabilities
        self.n_workers = settings.workers if workers is None else workers
        self._ctx = multiprocessing.get_context("spawn")
        self._slots: dict[int, _Slot] = {}
        self._lock = threading.Lock()  # the slots, for the dispatching and supervising threads
        self._stop = threading.Event()
        self._supervisor: threading.Thread | None = None
        self._generation = 0

    # ---------------------------------------------------------------- dispatcher

    def dispatch(self, evaluation_ids: Sequence[int], track: str | None = None) -> None:
        """Wake every worker (a busy one takes the wake-up when it is done)."""
        if not evaluation_ids:
            return
        with self._lock:
            for slot in self._slots.values():
                slot.wake()

    # ---------------------------------------------------------------- lifecycle

    def _spawn(self, number: int) -> None:
        self._generation += 1
        worker_id = f"{socket.gethostname()}:embedded-{number}:{self._generation}"
        reader, writer = self._ctx.Pipe(duplex=False)
        proc = self._ctx.Process(
            target=worker_process.main,
            args=(self.settings.model_dump_json(), reader, worker_id, self.capabilities.as_dict()),
            name=f"lbd-worker-{number}",
            daemon=False,
        )
        proc.start()
        reader.close()  # the child has its own copy
        os.set_blocking(writer.fileno(), False)  # dispatching never waits for a worker
        self._slots[number] = _Slot(proc, writer, worker_id)
        log.info("started worker %s (pid %s)", worker_id, proc.pid)

    def start(self) -> None:
        with self._lock:
            for number in range(self.n_workers):
                self._spawn(number)
        self._supervisor = threading.Thread(
            target=self._supervise, name="lbd-supervisor", daemon=True
        )
        self._supervisor.start()

    def _take_back(self, slot: _Slot, exitcode: int | None) -> None:
        """Requeue what the dead worker was running and mark it stopped."""
        try:
            with self.db.write() as session:
                report = janitor.take_back(
                    session,
                    self.settings,
                    slot.worker_id,
                    now=utcnow(),
                    dispatcher=self,
                    exitcode=exitcode,
                )
        except Exception:
            log.exception("could not take back the evaluations of %s", slot.worker_id)
            return  # the janitor will, once their leases lapse
        if report.changed:
            log.warning(
                "worker %s exited with %s: requeued %s, failed %s",
                slot.worker_id,
                exitcode,
                report.requeued,
                report.failed,
            )

    def _supervise(self) -> None:
        tick = min(self.settings.janitor_seconds, 1.0)
        while not self._stop.is_set():
            with self._lock:
                running = {s.proc.sentinel: s for s in self._slots.values() if s.restart_at is None}
            ready: list[Any] = wait_for_exit(list(running), timeout=tick) if running else []
            if not running:
                self._stop.wait(tick)
            for sentinel in ready:
                slot = running[sentinel]
                slot.proc.join(1)
                exitcode = slot.proc.exitcode
                if self._stop.is_set():
                    return
                log.warning("worker process %s exited with %s", slot.proc.pid, exitcode)
                self._take_back(slot, exitcode)
                slot.close()
                young = time.monotonic() - slot.started < YOUNG_DEATH_S
                slot.restart_at = time.monotonic() + (self.settings.janitor_seconds if young else 0)
            now = time.monotonic()
            with self._lock:
                for number, slot in list(self._slots.items()):
                    if slot.restart_at is not None and now >= slot.restart_at:
                        if self._stop.is_set():
                            return
                        self._spawn(number)

    def stop(self, timeout: float = 30.0) -> None:
        """Ask workers to finish (an interrupted evaluation goes back to the queue), then wait."""
        self._stop.set()
        with self._lock:
            slots = list(self._slots.values())
        for slot in slots:
            slot.wake(worker_process.STOP)
        for slot in slots:
            if slot.proc.is_alive():
                slot.proc.terminate()  # SIGTERM: the worker stops its evaluation and releases it
        for slot in slots:
            slot.proc.join(timeout)
            if slot.proc.is_alive():
                log.warning("worker %s did not stop in %.0f s; killing it", slot.proc.pid, timeout)
                slot.proc.kill()
                slot.proc.join(5)
        if self._supervisor is not None:
            self._supervisor.join(timeout=5)
        for slot in slots:
            if slot.restart_at is None and slot.proc.exitcode not in (0, None):
                self._take_back(slot, slot.proc.exitcode)  # killed: its evaluations, at once
            slot.close()

    def alive(self) -> int:
        with self._lock:
            return sum(1 for s in self._slots.values() if s.proc.is_alive())
