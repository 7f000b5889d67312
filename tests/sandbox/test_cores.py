"""The host-wide allocator of reserved cores: which cores, one episode per core across processes,
waiting for a free one, and a core freed when its holder dies (even by SIGKILL)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sandbox.cores import (
    CorePlan,
    CoreWaitCancelledError,
    acquire,
    default_reserved,
    leave_reserved,
    lock_directory,
    parse_cpu_list,
    try_acquire,
)


def test_cpu_lists() -> None:
    assert parse_cpu_list("0-2,5") == (0, 1, 2, 5)
    assert parse_cpu_list("3") == (3,)
    assert parse_cpu_list("1,1-2") == (1, 2)
    for bad in ("a", "3-1", "1-", "-2"):
        with pytest.raises(ValueError, match="cpu list"):
            parse_cpu_list(bad)


def test_default_rule_keeps_one_core_free_where_there_are_more_than_two() -> None:
    assert default_reserved([0]) == (0,)
    assert default_reserved([0, 1]) == (0, 1)
    assert default_reserved([0, 1, 2]) == (1, 2)
    assert default_reserved([0, 1, 2, 3, 4, 5, 6, 7]) == (1, 2, 3, 4, 5, 6, 7)


def test_settings(tmp_path: Path) -> None:
    cpus = CorePlan.from_setting("auto").cpus
    assert CorePlan.from_setting("auto", tmp_path).reserved == default_reserved(cpus)
    off = CorePlan.from_setting("none")
    assert not off.enabled
    assert off.unreserved() == cpus
    chosen = CorePlan.from_setting(str(cpus[-1]), tmp_path)
    assert chosen.reserved == (cpus[-1],)
    assert chosen.lock_dir == tmp_path
    with pytest.raises(ValueError, match="not among the online cpus"):
        CorePlan.from_setting(str(max(cpus) + 1))
    assert chosen.describe()["reserved"] == [cpus[-1]]


def test_one_episode_per_core(tmp_path: Path) -> None:
    plan = CorePlan((0, 1), tmp_path, (0, 1))
    first = try_acquire(plan, prefer=1)
    second = try_acquire(plan)
    assert first is not None
    assert second is not None
    assert {first.core, second.core} == {0, 1}
    assert first.core == 1  # the search starts where asked: jobs spread over the cores
    assert try_acquire(plan) is None
    second.release()
    third = try_acquire(plan)
    assert third is not None
    assert third.core == second.core
    first.release()
    third.release()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cpu0.lock", "cpu1.lock"]
    assert (tmp_path / "cpu0.lock").stat().st_mode & 0o777 == 0o666


HOLDER = """
import sys, time
from pathlib import Path
from sandbox.cores import CorePlan, try_acquire
lease = try_acquire(CorePlan((0,), Path(sys.argv[1]), (0,)))
print("held" if lease else "busy", flush=True)
time.sleep(60)
"""


def test_another_process_holds_it_until_it_dies(tmp_path: Path) -> None:
    plan = CorePlan((0,), tmp_path, (0,))
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(tmp_path)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None
        assert holder.stdout.readline().strip() == "held"
        assert try_acquire(plan) is None
        stops = iter([False, False, True])
        with pytest.raises(CoreWaitCancelledError):
            acquire(plan, should_stop=lambda: next(stops), poll_s=0.01)
        started = time.monotonic()
        holder.send_signal(signal.SIGKILL)  # no cleanup: the kernel drops the lock
        lease = acquire(plan, poll_s=0.01)
        assert lease.core == 0
        assert lease.waited_s <= time.monotonic() - started + 0.01
        lease.release()
    finally:
        holder.kill()
        holder.wait()
        assert holder.stdout is not None
        holder.stdout.close()


def test_an_unusable_lock_directory_falls_back(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    plan = CorePlan((0,), blocker / "cores", (0,))
    directory = lock_directory(plan)
    assert directory != plan.lock_dir
    assert directory.is_dir()


def test_leaving_the_reserved_cores() -> None:
    before = os.sched_getaffinity(0)
    try:
        cpus = tuple(sorted(before))
        assert leave_reserved(CorePlan(cpus, cpus=cpus)) is None  # nowhere else to go
        assert leave_reserved(CorePlan((), cpus=cpus)) is None
        if len(cpus) >= 2:
            rest = leave_reserved(CorePlan(cpus[1:], cpus=cpus))
            assert rest == cpus[:1]
            assert os.sched_getaffinity(0) == set(cpus[:1])
    finally:
        os.sched_setaffinity(0, before)
