"""The split of an answer's wall time into the controller's own time and platform time.

The arithmetic on given samples first (what may and may not count as platform time), then the
kernel's real numbers: threads that wait behind their own siblings get no credit; a process that
waits behind a stranger on its core does.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from sandbox import timing
from sandbox.runners.local import ProcessTree
from sandbox.timing import TaskSample, external_delay, late_cause, split

MS = 1e-3


def sample(cpu_ms: float, threads: dict[int, tuple[float, float]], throttled_ms: float = 0.0):  # type: ignore[no-untyped-def]
    return TaskSample(
        cpu_ms * MS, {t: (c * MS, d * MS) for t, (c, d) in threads.items()}, throttled_ms * MS
    )


def test_a_lone_threads_wait_is_external() -> None:
    before = sample(0, {1: (0, 0), 2: (0, 0)})
    after = sample(61, {1: (60, 30), 2: (1, 2)})  # main computed 60 ms and waited 30 behind others
    # main's wait: 30 ms minus what its sibling used (1 ms); the sibling's 2 ms could all have
    # been spent behind main's 60 ms of CPU, so it counts nothing
    assert external_delay(before, after) == pytest.approx(29 * MS)


def test_waits_behind_the_controllers_own_threads_are_not_platform_time() -> None:
    """Three threads sharing one core: each waits while the other two run."""
    before = sample(0, {1: (0, 0), 2: (0, 0), 3: (0, 0)})
    after = sample(60, {1: (20, 40), 2: (20, 40), 3: (20, 40)})
    assert external_delay(before, after) == pytest.approx(0.0, abs=1e-12)


def test_the_zeromq_io_threads_wait_is_taken_at_its_word() -> None:
    """The controller's main thread blocks while its I/O thread, held up, hands over the
    request: that wait was not behind main's CPU, though main computed in the same interval.
    Only one thread gets this trust."""
    before = sample(0, {1: (0, 0), 2: (0, 0), 3: (0, 0)})
    after = sample(61, {1: (60, 0), 2: (1, 20), 3: (0, 20)})
    assert external_delay(before, after) == pytest.approx(0.0, abs=1e-12)
    trusted = TaskSample(after.cpu_s, after.threads, 0.0, None, transport=2)
    assert external_delay(before, trusted) == pytest.approx(20 * MS)


def test_quota_throttling_is_the_controllers_own_doing() -> None:
    before = sample(0, {1: (0, 0)})
    after = sample(50, {1: (50, 50)}, throttled_ms=50)
    assert external_delay(before, after) == 0.0


def test_threads_born_in_the_interval_count_from_zero_and_the_dead_are_gone() -> None:
    before = sample(10, {1: (10, 5), 9: (3, 3)})
    after = sample(30, {1: (20, 5), 2: (10, 7)})  # 9 exited, 2 is new
    # thread 1 waited nothing more; thread 2 waited 7 ms, of which up to 10 ms (thread 1's CPU)
    # may have been behind thread 1
    assert external_delay(before, after) == 0.0
    after = sample(30, {1: (20, 5), 2: (10, 17)})
    assert external_delay(before, after) == pytest.approx(7 * MS)


def test_platform_time_never_exceeds_the_time_the_controller_was_not_computing() -> None:
    before = sample(0, {1: (0, 0)})
    after = sample(60, {1: (60, 200)})  # an implausible wait: capped by wall - cpu
    parts = split(100 * MS, before, after, harness_wait_s=50 * MS, between_cpu_s=2 * MS)
    assert parts.platform_s == pytest.approx(40 * MS)
    assert parts.own_s == pytest.approx(62 * MS)  # 60 computing + 2 between steps
    assert parts.controller_cpu_s == pytest.approx(62 * MS)
    assert parts.own_s >= parts.controller_cpu_s


def test_without_samples_everything_is_the_controllers() -> None:
    parts = split(0.1, None, None, harness_wait_s=0.05, between_cpu_s=0.01)
    assert (parts.own_s, parts.platform_s) == (pytest.approx(0.11), 0.0)


def test_sleeping_is_own_time() -> None:
    before = sample(0, {1: (0, 0)})
    after = sample(0.2, {1: (0.2, 0.1)})
    parts = split(100 * MS, before, after)
    assert parts.own_s == pytest.approx(99.9 * MS)
    assert late_cause(parts.own_s, parts.controller_cpu_s, 80 * MS) == "wait"


def test_stolen_time_is_platform_time() -> None:
    before = sample(0, {1: (0, 0)})
    after = sample(50, {1: (50, 0)})
    parts = split(80 * MS, before, after, stolen_s=20 * MS)
    assert parts.platform_s == pytest.approx(20 * MS)
    assert timing.StealClock(min(os.sched_getaffinity(0))).seconds() is not None


def test_interrupts_charged_to_the_controller_are_platform_time() -> None:
    """The kernel charges interrupt handling to the thread it interrupts: a burst of another's
    disk I/O on the controller's core shows as the controller's CPU, and is the platform's."""
    before = sample(0, {1: (0, 0)})
    after = sample(100, {1: (100, 0)})  # 100 ms of 'CPU' in 100 ms, 40 ms of it interrupts
    parts = split(100 * MS, before, after, stolen_s=40 * MS)
    assert parts.platform_s == pytest.approx(40 * MS)
    assert parts.own_s == pytest.approx(60 * MS)
    # no more than the core's interrupt time is ever taken off
    assert split(100 * MS, before, after, stolen_s=0).own_s == pytest.approx(100 * MS)


def test_late_causes() -> None:
    assert late_cause(0.09, 0.088, 0.08) == "cpu"
    assert late_cause(0.09, 0.001, 0.08) == "wait"
    assert late_cause(0.05, 0.05, 0.08) == "platform"  # only a wall-clock rule makes it late


def test_an_unreported_wait_is_seen_from_thread_states() -> None:
    earlier = sample(10, {1: (10, 0), 2: (0, 0)})
    waiting = TaskSample(0.01, {1: (0.01, 0.0), 2: (0.0, 0.0)}, 0.0, frozenset({1}))
    running = TaskSample(0.014, {1: (0.014, 0.0), 2: (0.0, 0.0)}, 0.0, frozenset({1}))
    asleep = TaskSample(0.01, {1: (0.01, 0.0), 2: (0.0, 0.0)}, 0.0, frozenset())
    assert waiting.pending_wait(earlier, 0.005)
    assert not running.pending_wait(earlier, 0.005)
    assert not asleep.pending_wait(earlier, 0.005)
    # waiting behind its own sibling, which used the core meanwhile: the controller's doing
    behind = TaskSample(0.0145, {1: (0.01, 0.0), 2: (0.0045, 0.0)}, 0.0, frozenset({1, 2}))
    assert not behind.pending_wait(earlier, 0.005)


def test_summaries() -> None:
    own = np.array([0.060] * 98 + [0.070, 0.075])
    platform = np.array([0.0] * 99 + [0.5])
    summary = timing.summarise(own, platform, ["cpu", "cpu", "wait"])
    assert summary["own_ms"]["p50"] == pytest.approx(60.0)
    assert summary["own_ms"]["max"] == pytest.approx(75.0)
    assert summary["platform_ms"]["max"] == pytest.approx(500.0)
    assert summary["late_by_cause"] == {"cpu": 2, "wait": 1, "platform": 0}


# ------------------------------------------------------------------------------- real kernel

SPINNERS = """
import hashlib, sys, threading, time
block = b"x" * (1 << 16)
burst = float(sys.argv[2])
def spin():
    while True:
        end = time.monotonic() + burst
        while time.monotonic() < end:
            hashlib.sha256(block).digest()
        time.sleep(1.0 - burst if burst < 1.0 else 0)
for _ in range(int(sys.argv[1])):
    threading.Thread(target=spin, daemon=True).start()
time.sleep(60)
"""


def _spinning(
    cpu: int, threads: int, burst: float = 1.0, nice: int = 0, own_group: bool = False
) -> subprocess.Popen[bytes]:
    """``threads`` threads on ``cpu``, each busy ``burst`` s of every second (1: always).
    ``own_group``: in a session of its own whose scheduler autogroup gets ``nice`` (with
    autogroups, nice ranks threads only within a session; sessions share a core evenly)."""
    proc = subprocess.Popen(
        ["taskset", "-c", str(cpu), "nice", "-n", str(nice), sys.executable, "-c", SPINNERS,
         str(threads), str(burst)],
        start_new_session=own_group,
    )  # fmt: skip
    if own_group:
        with contextlib.suppress(OSError):
            Path(f"/proc/{proc.pid}/autogroup").write_text(str(nice))
    time.sleep(0.3)  # threads started
    return proc


def _measure(proc: subprocess.Popen[bytes], seconds: float) -> tuple[float, float, float, float]:
    """Platform time, CPU time, the threads' summed raw run-queue waits, wall time."""
    tree = ProcessTree(proc.pid)  # taskset and nice exec the interpreter: the pid stays
    before = tree.sample()
    t0 = time.perf_counter()
    time.sleep(seconds)
    after = tree.sample()
    wall = time.perf_counter() - t0
    tree.close()
    parts = split(wall, before, after)
    raw = sum(d for _, d in after.threads.values()) - sum(d for _, d in before.threads.values())
    return parts.platform_s, after.cpu_s - before.cpu_s, raw, wall


@pytest.mark.skipif(not timing.schedstat_available(), reason="no per-thread schedstat")
def test_waits_behind_siblings_earn_no_credit_for_sleeping() -> None:
    """Three threads spin together a third of each second, then sleep: they waited for each
    other about two thirds of a second in all. Taken at face value that would excuse most of
    the sleep; as the split counts it, almost none. (At nice -15, so that whatever else the
    machine runs barely adds waits of its own.)"""
    if os.geteuid() != 0:
        pytest.skip("needs root, to keep the machine's other load off the controller")
    controller = _spinning(max(os.sched_getaffinity(0)), 3, burst=0.35, nice=-15, own_group=True)
    try:
        time.sleep(0.7)  # in phase with a burst start, give or take
        platform, cpu, raw, wall = _measure(controller, 2.0)
    finally:
        controller.kill()
        controller.wait()
    naive = min(raw, wall - cpu)  # a split that took every wait as the platform's
    assert naive > 0.4, (raw, cpu, wall)
    assert platform < 0.5 * naive, (platform, naive)
    assert wall - platform >= cpu - 1e-9


@pytest.mark.skipif(not timing.schedstat_available(), reason="no per-thread schedstat")
def test_a_strangers_time_on_the_core_is_platform_time() -> None:
    cpu = max(os.sched_getaffinity(0))
    controller = _spinning(cpu, 1)
    try:
        stranger = _spinning(cpu, 1, nice=-5 if os.geteuid() == 0 else 0)
        try:
            platform, used, _, wall = _measure(controller, 1.0)
        finally:
            stranger.kill()
            stranger.wait()
    finally:
        controller.kill()
        controller.wait()
    assert platform > 0.15 * wall, (platform, used, wall)  # the stranger had at least half
    assert wall - platform >= used - 1e-9  # own time never below the CPU used


def test_harness_threads_are_found() -> None:
    import zmq

    context = zmq.Context(io_threads=1)
    sock = context.socket(zmq.DEALER)
    try:
        harness = timing.HarnessThreads()
        deadline = time.monotonic() + 5
        while len(seen := harness.sample()) < 2 and time.monotonic() < deadline:
            time.sleep(0.06)  # libzmq names its I/O thread once the thread runs
        assert sorted(seen) == [0, 1], seen  # this thread and the context's I/O thread
        hashlib.sha256(b"x" * (1 << 20)).digest()
        assert harness.sample()[0][0] >= seen[0][0]
        assert threading.get_native_id() > 0
    finally:
        sock.close(linger=0)
        context.term()
