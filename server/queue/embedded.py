"""The embedded executor of ``lbd serve``: evaluation worker processes on this machine.

Evaluations never run in the API's event loop or thread pool: they run in ``workers`` separate
processes (``spawn``), each with its own database connections. Dispatching puts a wake-up on a
shared inbox; which process takes it does not matter, every worker claims the next queued row by
priority. A supervisor thread restarts dead worker processes. (The janitor runs beside it, see
:mod:`server.queue.janitor_loop`.)
"""

from __future__ import annotations

import logging
import multiprocessing
import socket
import threading
from collections.abc import Sequence
from multiprocessing.context import SpawnProcess
from typing import Any

from server.db.engine import Database
from server.queue import worker_process
from server.queue.capabilities import Capabilities
from server.settings import Settings

log = logging.getLogger(__name__)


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
        self._inbox: Any = self._ctx.Queue()
        self._procs: dict[str, SpawnProcess] = {}
        self._stop = threading.Event()
        self._supervisor: threading.Thread | None = None
        self._generation = 0

    # ---------------------------------------------------------------- dispatcher

    def dispatch(self, evaluation_ids: Sequence[int], track: str | None = None) -> None:
        """Wake up to one idle worker per evaluation (none are started: nothing to wake)."""
        for _ in range(min(len(evaluation_ids), self.n_workers)):
            self._inbox.put_nowait(0)

    # ---------------------------------------------------------------- lifecycle

    def _spawn(self, slot: int) -> None:
        self._generation += 1
        worker_id = f"{socket.gethostname()}:embedded-{slot}:{self._generation}"
        proc = self._ctx.Process(
            target=worker_process.main,
            args=(
                self.settings.model_dump_json(),
                self._inbox,
                worker_id,
                self.capabilities.as_dict(),
            ),
            name=f"lbd-worker-{slot}",
            daemon=False,
        )
        proc.start()
        self._procs[str(slot)] = proc
        log.info("started worker %s (pid %s)", worker_id, proc.pid)

    def start(self) -> None:
        for slot in range(self.n_workers):
            self._spawn(slot)
        self._supervisor = threading.Thread(
            target=self._supervise, name="lbd-supervisor", daemon=True
        )
        self._supervisor.start()

    def _supervise(self) -> None:
        while not self._stop.wait(self.settings.janitor_seconds):
            for slot, proc in list(self._procs.items()):
                if not proc.is_alive() and not self._stop.is_set():
                    log.warning(
                        "worker process %s exited with %s; restarting", proc.pid, proc.exitcode
                    )
                    self._spawn(int(slot))

    def stop(self, timeout: float = 30.0) -> None:
        """Ask workers to finish (an interrupted evaluation goes back to the queue), then wait."""
        self._stop.set()
        for _ in self._procs:
            self._inbox.put(worker_process.STOP)
        for proc in self._procs.values():
            if proc.is_alive():
                proc.terminate()  # SIGTERM: the worker stops its evaluation and releases it
        for proc in self._procs.values():
            proc.join(timeout)
            if proc.is_alive():
                log.warning("worker %s did not stop in %.0f s; killing it", proc.pid, timeout)
                proc.kill()
                proc.join(5)
        if self._supervisor is not None:
            self._supervisor.join(timeout=5)
        self._inbox.close()

    def alive(self) -> int:
        return sum(1 for p in self._procs.values() if p.is_alive())
