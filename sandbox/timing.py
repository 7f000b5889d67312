"""Whose time an answer took: the controller's own, or the platform's (issue 16, item 2).

The wall time of an answer (request sent -> reply received) is split in two:

* **own time**: CPU time of the controller's processes, plus time it chose to wait (sleeping,
  blocked in a read of its own). Budgets apply to this. CPU the controller burns *between* steps
  (background threads while the simulator runs) is added to the next step's own time.
* **platform time**: time the controller wanted to run but did not (runnable, waiting in the
  kernel's run queue because something else had its core: ``/proc/TID/schedstat``, field 2),
  plus the time our own side of the transport (the harness thread and its ZeroMQ I/O thread) sat
  runnable in the run queue.

What the kernel reports is cumulative per thread; a :class:`TaskSample` holds it for a set of
threads at one instant. Two rules keep the split honest whatever a controller does:

* run-queue wait a thread of the controller spent behind *its own* other threads is not
  platform time: of a thread's wait, only what the rest of the controller's CPU use in the same
  interval cannot explain counts (``external_delay``). A controller that starts a hundred
  spinning threads on its core gets no credit for their waits;
* platform time never exceeds the wall time minus the controller's CPU time in the interval: it
  is only time in which the controller was *not* computing.

So own time is never less than the controller's CPU time, and a controller can never make itself
look stalled by the platform: with nobody but its harness on its core, own time is at least half
the wall time less the harness's CPU time (see ``docs/DESIGN.md`` "Timing"), far from the
wall-clock backstop (10x the budget) past which the harness reruns a trajectory as a platform
fault.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from simulators.bundle import FloatArray

NS: Final = 1e-9


@dataclass(frozen=True)
class TaskSample:
    """Cumulative times of a group of threads at one instant, in seconds.

    ``cpu_s``: CPU time of the whole group (a cgroup counts exited threads too);
    ``threads``: per live thread, ``(cpu_s, run_delay_s)`` from its schedstat;
    ``throttled_s``: time the group's CPU quota held it back (its own doing)."""

    cpu_s: float
    threads: Mapping[int, tuple[float, float]] = field(default_factory=dict)
    throttled_s: float = 0.0
    #: threads in state R (running or waiting to run), when asked for
    runnable: frozenset[int] | None = None

    def pending_wait(self, earlier: TaskSample) -> bool:
        """Whether a thread is waiting to run now whose wait the kernel has not reported yet (it
        adds a wait to schedstat only when the thread gets the CPU): runnable, and no CPU time
        since ``earlier``. A running thread's CPU time advances at least every scheduler tick,
        so a false alarm lasts a few milliseconds at most."""
        if not self.runnable:
            return False
        for tid in self.runnable:
            now = self.threads.get(tid)
            then = earlier.threads.get(tid)
            if now is not None and (then is None or now[0] <= then[0]):
                return True
        return False


def read_schedstat(path: str) -> tuple[float, float] | None:
    """``(cpu_s, run_delay_s)`` of one thread from its ``schedstat`` file; None when it is gone."""
    try:
        with open(path, "rb") as fh:
            fields = fh.read().split()
        return int(fields[0]) * NS, int(fields[1]) * NS
    except (OSError, ValueError, IndexError):
        return None


def schedstat_available() -> bool:
    """Whether this kernel reports per-thread run-queue waits (CONFIG_SCHED_INFO)."""
    return read_schedstat("/proc/thread-self/schedstat") is not None


def thread_times(tids: Iterable[int], proc: str = "/proc") -> dict[int, tuple[float, float]]:
    """``(cpu_s, run_delay_s)`` of each live thread in ``tids``."""
    out = {}
    for tid in tids:
        times = read_schedstat(f"{proc}/{tid}/schedstat")
        if times is not None:
            out[tid] = times
    return out


def runnable_threads(tids: Iterable[int], proc: str = "/proc") -> frozenset[int]:
    """The threads among ``tids`` in state R (``/proc/TID/stat``, the field after the name)."""
    out = set()
    for tid in tids:
        try:
            with open(f"{proc}/{tid}/stat", "rb") as fh:
                raw = fh.read()
        except OSError:
            continue
        if raw[raw.rfind(b")") + 2 : raw.rfind(b")") + 3] == b"R":
            out.add(tid)
    return frozenset(out)


def external_delay(before: TaskSample, after: TaskSample) -> float:
    """Run-queue wait of the group's threads between two samples that its own CPU use does not
    explain (seconds): per thread, its wait minus the CPU the group's *other* threads used in the
    interval (at most that much of the wait can have been spent behind them), and the group's
    quota throttling taken off (a throttled group waits because it used its share)."""
    cpu = max(0.0, after.cpu_s - before.cpu_s)
    total = 0.0
    for tid, (cpu1, delay1) in after.threads.items():
        cpu0, delay0 = before.threads.get(tid, (0.0, 0.0))
        others = max(0.0, cpu - max(0.0, cpu1 - cpu0))
        total += max(0.0, (delay1 - delay0) - others)
    return max(0.0, total - max(0.0, after.throttled_s - before.throttled_s))


def harness_delay(
    before: Mapping[int, tuple[float, float]],
    after: Mapping[int, tuple[float, float]],
    main_since: Mapping[int, tuple[float, float]] | None = None,
) -> float:
    """Run-queue wait of the harness's threads on the answer path between two samples
    (:meth:`HarnessThreads.sample`). The calling thread (key 0) also wakes up on its own to
    look at the controller; only its wait since ``main_since`` (a sample taken just before its
    last poll, the one the answer woke) held the answer up."""
    total = 0.0
    for key, (_, delay1) in after.items():
        base = main_since if key == 0 and main_since is not None else before
        delay0 = base.get(key, (0.0, 0.0))[1]
        total += max(0.0, delay1 - delay0)
    return total


@dataclass(frozen=True)
class Split:
    """One answer's wall time, split (seconds)."""

    wall_s: float
    cpu_s: float  # the controller's CPU during the wait
    between_cpu_s: float  # the controller's CPU since its previous answer, before this request
    platform_s: float

    @property
    def own_s(self) -> float:
        return self.between_cpu_s + self.wall_s - self.platform_s

    @property
    def controller_cpu_s(self) -> float:
        return self.between_cpu_s + self.cpu_s


def split(
    wall_s: float,
    before: TaskSample | None,
    after: TaskSample | None,
    *,
    harness_wait_s: float = 0.0,
    between_cpu_s: float = 0.0,
) -> Split:
    """The split of an answer that took ``wall_s``, from controller samples taken at the request
    and at the answer, and the harness's own run-queue wait in between. Without samples (a
    runner that cannot measure) everything is the controller's, as under a wall-clock rule."""
    if before is None or after is None:
        return Split(wall_s, 0.0, max(0.0, between_cpu_s), 0.0)
    cpu = max(0.0, after.cpu_s - before.cpu_s)
    idle = max(0.0, wall_s - cpu)
    platform = min(external_delay(before, after) + max(0.0, harness_wait_s), idle)
    return Split(wall_s, cpu, max(0.0, between_cpu_s), max(0.0, platform))


class HarnessThreads:
    """The harness's threads on the answer path: the calling thread and the ZeroMQ I/O threads
    of this process (libzmq names them ``ZMQbg/IO/n``). Found once the channel exists."""

    def __init__(self) -> None:
        me = os.getpid()
        task_dir = f"/proc/{me}/task"
        self._paths = [f"{task_dir}/{threading.get_native_id()}/schedstat"]
        try:
            tids = os.listdir(task_dir)
        except OSError:
            tids = []
        for tid in tids:
            try:
                with open(f"{task_dir}/{tid}/comm", "rb") as fh:
                    name = fh.read().strip()
            except OSError:
                continue
            if name.startswith(b"ZMQbg/IO"):
                self._paths.append(f"{task_dir}/{tid}/schedstat")

    def sample(self) -> dict[int, tuple[float, float]]:
        out = {}
        for index, path in enumerate(self._paths):
            times = read_schedstat(path)
            if times is not None:
                out[index] = times
        return out


# ------------------------------------------------------------------------------------------
# Summaries for provenance and the submission page


def percentiles_ms(values: Sequence[float] | FloatArray) -> dict[str, float]:
    """p50, p99 and max of per-step seconds, in milliseconds (NaN entries ignored)."""
    arr = np.asarray(values, dtype=np.float64)
    arr = arr[np.isfinite(arr)]
    if arr.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    return {
        "p50": float(np.percentile(arr, 50) * 1e3),
        "p99": float(np.percentile(arr, 99) * 1e3),
        "max": float(arr.max() * 1e3),
    }


#: why a step was late: the controller was computing, it was waiting of its own accord (sleep,
#: blocking read), or (wall-clock rules only: ``strict_2021``) the platform held it up
LATE_CAUSES: Final = ("cpu", "wait", "platform")


def late_cause(own_s: float, controller_cpu_s: float | None, budget_s: float) -> str:
    """The cause of a late step from its split: ``platform`` when the controller's own time was
    within the budget (only a wall-clock rule makes such a step late), else ``cpu`` when at least
    half its own time was CPU, else ``wait``."""
    if own_s <= budget_s:
        return "platform"
    if controller_cpu_s is not None and controller_cpu_s >= 0.5 * own_s:
        return "cpu"
    return "wait"


def summarise(own_s: FloatArray, platform_s: FloatArray, causes: Iterable[str]) -> dict[str, Any]:
    """What provenance keeps of one trajectory's per-step split."""
    counts = dict.fromkeys(LATE_CAUSES, 0)
    for cause in causes:
        counts[cause] = counts.get(cause, 0) + 1
    return {
        "own_ms": percentiles_ms(own_s),
        "platform_ms": percentiles_ms(platform_s),
        "late_by_cause": counts,
    }
