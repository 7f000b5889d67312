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
  is only time in which the controller was *not* computing. (The kernel charges interrupt
  handling to the thread it interrupts, so near a late decision the interrupt and steal time of
  the controller's core, :class:`StealClock`, is taken off that CPU time and counted as the
  platform's.)

So own time is never less than the controller's CPU time less its core's interrupt and steal
time, and a controller can never make itself
look stalled by the platform: with nobody but its harness on its core, own time is at least half
the wall time less the harness's CPU time (see ``docs/DESIGN.md`` "Timing"), far from the
wall-clock backstop (10x the budget) past which the harness reruns a trajectory as a platform
fault.
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from simulators.bundle import FloatArray

__all__ = [
    "LATE_CAUSES",
    "HarnessThreads",
    "Split",
    "StealClock",
    "TaskSample",
    "ThreadReader",
    "external_delay",
    "harness_delay",
    "late_cause",
    "percentiles_ms",
    "runnable_threads",
    "schedstat_available",
    "split",
    "summarise",
]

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
    #: the controller's ZeroMQ I/O thread, if it has one: it carries requests and answers
    #: while the rest of the controller waits for it, so its waits are never its siblings'
    transport: int | None = None

    def pending_wait(self, earlier: TaskSample, interval_s: float) -> bool:
        """Whether a thread waits to run now that the kernel has not reported yet (it adds a
        wait to schedstat only when the thread gets the CPU), held up by someone else: a thread
        runnable now and without CPU time since ``earlier``, ``interval_s`` ago, while the group
        as a whole used less than half of that time (had it used its core, the thread waited
        behind its siblings: the controller's own doing). A running thread's CPU time advances
        at least every scheduler tick, so a false alarm lasts a few milliseconds at most."""
        if not self.runnable or self.cpu_s - earlier.cpu_s >= 0.5 * interval_s:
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


class ThreadReader:
    """Per-thread schedstat through descriptors kept open (one ``pread`` per thread and sample;
    the kernel writes the file afresh at offset 0), and each thread's name, read once."""

    def __init__(self, proc: str = "/proc") -> None:
        self._proc = proc
        self._fds: dict[int, int] = {}
        self.names: dict[int, bytes] = {}

    def times(self, tids: Iterable[int]) -> dict[int, tuple[float, float]]:
        """``(cpu_s, run_delay_s)`` of each live thread in ``tids``."""
        wanted = list(tids)
        for tid in set(self._fds) - set(wanted):
            self._drop(tid)
        out = {}
        for tid in wanted:
            try:
                fd = self._fds.get(tid)
                if fd is None:
                    fd = os.open(f"{self._proc}/{tid}/schedstat", os.O_RDONLY | os.O_CLOEXEC)
                    self._fds[tid] = fd
                    self.names[tid] = thread_name(tid, self._proc)
                fields = os.pread(fd, 128, 0).split()
                out[tid] = (int(fields[0]) * NS, int(fields[1]) * NS)
            except (OSError, ValueError, IndexError):
                self._drop(tid)
        return out

    def transport(self, tids: Iterable[int]) -> int | None:
        return transport_thread({t: self.names.get(t, b"") for t in tids})

    def _drop(self, tid: int) -> None:
        fd = self._fds.pop(tid, None)
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)

    def close(self) -> None:
        for tid in list(self._fds):
            self._drop(tid)


def transport_thread(names: Mapping[int, bytes]) -> int | None:
    """The first ZeroMQ I/O thread among ``tid -> name`` (libzmq names them ``ZMQbg/IO/n``)."""
    io = [tid for tid, name in names.items() if name.startswith(b"ZMQbg/IO")]
    return min(io) if io else None


def thread_name(tid: int, proc: str = "/proc") -> bytes:
    try:
        with open(f"{proc}/{tid}/comm", "rb") as fh:
            return fh.read().strip()
    except OSError:
        return b""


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
    quota throttling taken off (a throttled group waits because it used its share). One thread
    is taken at its word, the ZeroMQ I/O thread (``transport``): the rest of the controller waits
    for it to hand over the request, so its wait was not spent behind them. (A controller that
    names another thread so gains at most that thread's waits, which the wall-minus-CPU cap of
    :func:`split` bounds.)"""
    cpu = max(0.0, after.cpu_s - before.cpu_s)
    total = 0.0
    for tid, (cpu1, delay1) in after.threads.items():
        cpu0, delay0 = before.threads.get(tid, (0.0, 0.0))
        others = 0.0 if tid == after.transport else max(0.0, cpu - max(0.0, cpu1 - cpu0))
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
    stolen_s: float = 0.0,
) -> Split:
    """The split of an answer that took ``wall_s``, from controller samples taken at the request
    and at the answer, the harness's own run-queue wait in between and the time the controller's
    core spent on others' behalf (``stolen_s``: hypervisor steal and interrupt handling,
    :class:`StealClock`). Interrupts are charged to whichever thread they interrupt, so the
    controller's measured CPU may hold up to ``stolen_s`` that was not its own: the cap on
    platform time is the wall time less the CPU time less that. Without samples (a runner that
    cannot measure) everything is the controller's, as under a wall-clock rule."""
    if before is None or after is None:
        return Split(wall_s, 0.0, max(0.0, between_cpu_s), 0.0)
    cpu = max(0.0, after.cpu_s - before.cpu_s)
    stolen = max(0.0, stolen_s)
    idle = max(0.0, wall_s - max(0.0, cpu - stolen))
    waits = external_delay(before, after) + max(0.0, harness_wait_s) + stolen
    return Split(wall_s, cpu, max(0.0, between_cpu_s), max(0.0, min(waits, idle)))


class StealClock:
    """Time one of our (virtual) cpus spent on others' behalf, from its line of ``/proc/stat``
    (printed in clock ticks, 10 ms):

    * ``steal``: the hypervisor ran something else. While a vCPU is away its thread neither runs
      nor waits in our kernel's run queue, so without this the time would look like the
      controller's own;
    * ``irq`` and ``softirq``: interrupt handling (block I/O completions, network, timers of the
      whole host). Without ``CONFIG_IRQ_TIME_ACCOUNTING`` the kernel charges it to the thread it
      interrupted, so a burst of another's disk I/O on the controller's core shows as the
      controller's CPU (seen: 70 ms in one step on a busy host).

    Reading the file costs some 30 us, so the harness reads it only around steps that may be
    late."""

    def __init__(self, cpu: int) -> None:
        self._prefix = f"cpu{cpu} ".encode()
        self._tick = 1.0 / (os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100)
        self._fd: int | None = None

    def seconds(self) -> float | None:
        try:
            if self._fd is None:
                self._fd = os.open("/proc/stat", os.O_RDONLY | os.O_CLOEXEC)
            raw = os.pread(self._fd, 1 << 14, 0)
        except OSError:
            return None
        for line in raw.split(b"\n"):
            if line.startswith(self._prefix):
                fields = line.split()  # cpuN user nice system idle iowait irq softirq steal
                if len(fields) <= 8:
                    return None
                return (int(fields[6]) + int(fields[7]) + int(fields[8])) * self._tick
        return None

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class HarnessThreads:
    """The harness's threads on the answer path: the calling thread and the ZeroMQ I/O threads
    of this process (libzmq names them ``ZMQbg/IO/n`` once they run, so they are looked for
    again until found)."""

    def __init__(self, on_found: Callable[[int], None] | None = None) -> None:
        self._on_found = on_found
        self._task_dir = f"/proc/{os.getpid()}/task"
        self._paths = [f"{self._task_dir}/{threading.get_native_id()}/schedstat"]
        self._io_found = False
        self._looked_at = -1.0
        self._find_io_threads()

    def _find_io_threads(self) -> None:
        self._looked_at = time.monotonic()
        try:
            tids = os.listdir(self._task_dir)
        except OSError:
            return
        for tid in tids:
            try:
                with open(f"{self._task_dir}/{tid}/comm", "rb") as fh:
                    name = fh.read().strip()
            except OSError:
                continue
            path = f"{self._task_dir}/{tid}/schedstat"
            if name.startswith(b"ZMQbg/IO") and path not in self._paths:
                self._paths.append(path)
                self._io_found = True
                if self._on_found is not None:
                    self._on_found(int(tid))

    def sample(self) -> dict[int, tuple[float, float]]:
        """``index -> (cpu_s, run_delay_s)``; index 0 is the calling thread."""
        if not self._io_found and time.monotonic() - self._looked_at >= 0.05:
            self._find_io_threads()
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
