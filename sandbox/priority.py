"""The harness process's scheduling priority: it runs before any controller on its reserved core.

Real-time (``SCHED_FIFO``, the lowest priority, reset on fork) where the process may, else nice
-10; either needs ``CAP_SYS_NICE``. The harness's ZeroMQ I/O thread, which carries its requests
and answers, is promoted to the same priority when it is found.
"""

from __future__ import annotations

import contextlib
import os
from typing import Final

__all__ = ["HARNESS_NICE", "HARNESS_RT_PRIORITY", "promote_thread", "raise_priority"]

#: a job's harness process runs before any controller on its core: real-time (SCHED_FIFO, the
#: lowest priority) where it may, else at this nice value (either needs CAP_SYS_NICE)
HARNESS_RT_PRIORITY: Final = 1
HARNESS_NICE: Final = -10


def raise_priority() -> str:
    """Raise the calling thread's priority (threads it starts later, and processes, do not
    inherit it: ``SCHED_RESET_ON_FORK``; :func:`promote_thread` raises chosen ones); returns
    what it runs at, e.g. ``fifo 1`` or ``nice -10``."""
    try:
        os.sched_setscheduler(
            0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(HARNESS_RT_PRIORITY)
        )
        return f"fifo {HARNESS_RT_PRIORITY}"
    except (OSError, AttributeError):
        pass
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_OTHER | os.SCHED_RESET_ON_FORK, os.sched_param(0))
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, HARNESS_NICE)
    return f"nice {os.getpriority(os.PRIO_PROCESS, 0)}"


def promote_thread(tid: int) -> None:
    """Give thread ``tid`` of this process the calling thread's raised priority (the harness's
    ZeroMQ I/O thread, which carries its requests and answers)."""
    policy = os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
    with contextlib.suppress(OSError):
        if policy == os.SCHED_FIFO:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(HARNESS_RT_PRIORITY))
        else:
            os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, 0))
