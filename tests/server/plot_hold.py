"""What the plot process runs in tests/server/test_plot_heartbeat.py: module-level functions the
child process imports by name (this module imports no ``conftest``, whose name means another
file on the child's path)."""

from __future__ import annotations

import time
from collections.abc import Sequence

from server.evaluation.job import EvaluationJob
from server.evaluation.outcome import RenderedPlot
from server.plots.data import ItemLike
from server.plots.stored import render_page_set

#: how long the lock is held: well past the test's lease
HOLD_SECONDS = 5.0


def hold_the_interpreter_lock(seconds: float, *, each: float = 1.2) -> None:
    """Products of big integers, each one C call of at least ``each`` seconds of CPU that keeps
    the lock. The operand is sized by this thread's CPU time, not the wall clock: on a loaded
    machine a product that took ``each`` seconds of wall time may take far less once the load
    is gone, and then not hold the lock as long as the test needs."""
    x = 7**400_000
    while True:  # grow the operand until one product takes ``each`` seconds of CPU
        started = time.thread_time()
        x * x
        if time.thread_time() - started >= each or x.bit_length() > 2**29:
            break
        x = x * x
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        x * x


def slow_render(job: EvaluationJob, items: Sequence[ItemLike]) -> tuple[RenderedPlot, ...]:
    """The page's plots, after holding the lock as a very slow figure would (runs in the child)."""
    hold_the_interpreter_lock(HOLD_SECONDS)
    return render_page_set(job, items)


def failing_render(job: EvaluationJob, items: Sequence[ItemLike]) -> tuple[RenderedPlot, ...]:
    raise ValueError("a figure that cannot be drawn")
