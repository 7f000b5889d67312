"""The worker's plots drawn in a child process, so that drawing cannot starve the heartbeat.

Matplotlib draws in C code that holds the interpreter lock for long stretches: while a worker
drew a result's page plots (:func:`server.plots.stored.attach`) in its own process, its heartbeat
thread got the lock only between those stretches, and a renewal needs it a dozen times (a 0.51 s
margin was seen on a 6 s lease). Here the drawing runs in one long-lived child process per
worker process (started once, matplotlib imported once), and the worker waits for its answer
on a pipe, which releases the lock: the heartbeat renews on time however long a figure takes.

The child only renders (bundle files in, image bytes out); it never touches the database. One
that dies, hangs past :data:`DRAW_SECONDS` or is abandoned because the evaluation must stop is
killed and replaced at the next draw; the plots of that result are then drawn on their first
request instead (:func:`server.plots.stored.attach` never fails an evaluation over its plots).
"""

from __future__ import annotations

import logging
import multiprocessing
import threading
import time
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Any

from server.evaluation.job import EvaluationJob
from server.evaluation.outcome import RenderedPlot
from server.plots.data import ItemLike

log = logging.getLogger(__name__)

#: the longest a result's page plots may take to draw (a few seconds on a loaded host)
DRAW_SECONDS = 300.0
#: how often a waiting draw asks whether the evaluation must stop
_POLL_SECONDS = 0.25

RenderFn = Callable[[EvaluationJob, Sequence[ItemLike]], tuple[RenderedPlot, ...]]


class PlotProcessError(RuntimeError):
    """The child did not render the plots (it failed, died, timed out or was abandoned)."""


def _serve(conn: Connection, render: RenderFn | None) -> None:
    """The child's loop: one ``(job, items)`` in, ``(True, plots)`` or ``(False, why)`` out."""
    if render is None:
        from server.plots.stored import render_page_set

        render = render_page_set
    while True:
        try:
            job, items = conn.recv()
        except (EOFError, OSError):  # the worker is gone
            return
        try:
            answer: tuple[bool, Any] = (True, render(job, items))
        except Exception as exc:  # reported to the worker, which logs it
            answer = (False, f"{type(exc).__name__}: {exc}")
        conn.send(answer)


class PlotProcess:
    """A child process that renders a result's page plots; thread-safe (one draw at a time).

    ``render`` (a module-level function, so that the child can import it) replaces
    :func:`server.plots.stored.render_page_set`, for tests."""

    def __init__(self, render: RenderFn | None = None, *, draw_seconds: float = DRAW_SECONDS):
        self._render = render
        self._draw_seconds = draw_seconds
        self._lock = threading.Lock()
        self._proc: BaseProcess | None = None
        self._conn: Connection | None = None

    def start(self) -> None:
        """Start the child now (a worker does it before claiming anything), if not running."""
        with self._lock:
            self._ensure()

    def _ensure(self) -> Connection:
        if self._proc is not None and self._proc.is_alive() and self._conn is not None:
            return self._conn
        self._kill()
        ctx = multiprocessing.get_context("spawn")
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_serve, args=(child, self._render), name="lbd-plots", daemon=True)
        proc.start()
        child.close()
        self._proc, self._conn = proc, parent
        return parent

    def _kill(self) -> None:
        proc, conn = self._proc, self._conn
        self._proc = self._conn = None
        if conn is not None:
            conn.close()
        if proc is not None:
            if proc.is_alive():
                proc.kill()
            proc.join(5)

    def render(
        self,
        job: EvaluationJob,
        items: Sequence[ItemLike],
        *,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> tuple[RenderedPlot, ...]:
        """The page's plots of a result, drawn in the child; raises :class:`PlotProcessError`.

        Waits on the pipe (the interpreter lock released) and gives up, killing the child, past
        the time limit or once ``should_stop()`` (the lease was lost, the worker stops)."""
        with self._lock:
            conn = self._ensure()
            try:
                conn.send((job, tuple(items)))
                deadline = time.monotonic() + self._draw_seconds
                while not conn.poll(_POLL_SECONDS):
                    if should_stop():
                        raise PlotProcessError("abandoned: the evaluation is stopping")
                    if time.monotonic() >= deadline:
                        raise PlotProcessError(f"not drawn within {self._draw_seconds:g} s")
                    if self._proc is None or not self._proc.is_alive():
                        raise PlotProcessError("the plot process exited")
                ok, value = conn.recv()
            except PlotProcessError:
                self._kill()
                raise
            except (EOFError, OSError) as exc:
                self._kill()
                raise PlotProcessError(f"the plot process exited ({exc!r})") from exc
            if not ok:
                raise PlotProcessError(str(value))
            plots: tuple[RenderedPlot, ...] = value
            return plots

    def close(self) -> None:
        with self._lock:
            self._kill()


_shared: PlotProcess | None = None
_shared_lock = threading.Lock()


def shared() -> PlotProcess:
    """The process-wide plot process (every worker of a process shares one child)."""
    global _shared
    with _shared_lock:
        if _shared is None:
            _shared = PlotProcess()
        return _shared
