"""A controller container's cgroup: where it is, what it used, and the parent all of them share.

Controller containers are created under a cgroup parent of their own (``lbd-timed``; a slice
under systemd's cgroup driver), not the engine's default ``docker``. That parent carries the
host-wide protections of issue 16 item 3, the same for every worker on the host: a CPU weight
above ordinary processes (so a busy host does not starve a timed episode of the core it was
given), a memory limit and a pids limit for all controllers together (so that however many
evaluations run, their controllers cannot exhaust the host). The worker sets them when it may
write the cgroup tree (root on the host); ``deploy/host-setup.sh`` sets them for compose workers,
which see the tree read-only.

Per container we read, without a system call beyond ``pread``: its CPU time (v1
``cpuacct.usage``, v2 ``cpu.stat usage_usec``), its quota throttling (``throttled_time`` /
``throttled_usec``) and its threads (v1 ``tasks``, v2 ``cgroup.threads``), whose run-queue waits
come from ``/proc/TID/schedstat`` (:mod:`sandbox.timing`).
"""

from __future__ import annotations

import contextlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from sandbox.timing import TaskSample, ThreadReader, runnable_threads

__all__ = [
    "CGROUP_ROOT",
    "PARENT_CPU_SHARES",
    "PARENT_CPU_WEIGHT_V2",
    "PARENT_MEMORY_FRACTION",
    "PARENT_NAME",
    "PARENT_PIDS",
    "ContainerCgroup",
    "apply_parent",
    "block_device_for",
    "find_container_cgroup",
    "parent_for",
]

log = logging.getLogger(__name__)

CGROUP_ROOT: Final = Path("/sys/fs/cgroup")
#: the cgroup parent of every controller container (cgroupfs driver; "<name>.slice" under systemd)
PARENT_NAME: Final = "lbd-timed"
#: CPU weight of the parent, against ordinary processes (1024 each, nice 0; v2: 100 each)
PARENT_CPU_SHARES: Final = 8192
PARENT_CPU_WEIGHT_V2: Final = 800
#: all controllers of the host together: this share of its memory, this many tasks
PARENT_MEMORY_FRACTION: Final = 0.5
PARENT_PIDS: Final = 8192


def parent_for(driver: str | None) -> str:
    """The ``cgroup_parent`` to create containers with, for the engine's cgroup driver (a
    systemd slice's name may not contain a dash: that would nest it)."""
    return f"{PARENT_NAME.replace('-', '')}.slice" if driver == "systemd" else f"/{PARENT_NAME}"


def _v2() -> bool:
    return (CGROUP_ROOT / "cgroup.controllers").exists()


def _mem_total() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def parent_settings() -> dict[str, str]:
    """file (relative to the parent, v1 ``controller/file``) -> value the parent should hold."""
    memory = _mem_total()
    mem_limit = None if memory is None else str(int(memory * PARENT_MEMORY_FRACTION))
    if _v2():
        out = {"cpu.weight": str(PARENT_CPU_WEIGHT_V2), "pids.max": str(PARENT_PIDS)}
        if mem_limit:
            out["memory.max"] = mem_limit
        return out
    out = {"cpu/cpu.shares": str(PARENT_CPU_SHARES), "pids/pids.max": str(PARENT_PIDS)}
    if mem_limit:
        out["memory/memory.limit_in_bytes"] = mem_limit
    return out


def _parent_file(parent: str, key: str) -> Path:
    name = parent.strip("/")
    if _v2():
        return CGROUP_ROOT / name / key
    controller, _, file = key.partition("/")
    return CGROUP_ROOT / controller / name / file


def apply_parent(parent: str) -> dict[str, Any]:
    """Set the parent's protections where we may (best effort); returns what it holds now."""
    state: dict[str, Any] = {"cgroup_parent": parent}
    for key, wanted in parent_settings().items():
        path = _parent_file(parent, key)
        if not _v2():  # v1: the engine would make it with the first container; we may sooner
            with contextlib.suppress(OSError):
                path.parent.mkdir(exist_ok=True)
        try:
            current = path.read_text().strip()
        except OSError:
            state[key] = None
            continue
        if current != wanted:
            try:
                path.write_text(wanted)
                current = path.read_text().strip()
            except OSError as exc:
                log.debug("cannot set %s to %s: %s", path, wanted, exc)
        state[key] = current
    return state


@dataclass
class ContainerCgroup:
    """The files of one container's cgroup that the harness reads on every step."""

    cpu_file: str  # v1 cpuacct.usage (ns) or v2 cpu.stat (usage_usec)
    stat_file: str | None  # cpu.stat with the throttling counter
    threads_file: str | None  # v1 tasks, v2 cgroup.threads

    def __post_init__(self) -> None:
        self._fds: dict[str, int] = {}
        self._reader = ThreadReader()

    def _read(self, path: str) -> str | None:
        try:
            fd = self._fds.get(path)
            if fd is None:
                fd = self._fds[path] = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
            return os.pread(fd, 1 << 16, 0).decode()
        except OSError:
            return None

    def cpu_seconds(self) -> float | None:
        raw = self._read(self.cpu_file)
        if raw is None:
            return None
        if self.cpu_file.endswith("cpuacct.usage"):
            return int(raw.strip()) / 1e9
        return _stat_field(raw, "usage_usec", 1e-6)

    def throttled_seconds(self) -> float:
        if self.stat_file is None:
            return 0.0
        raw = self._read(self.stat_file)
        if raw is None:
            return 0.0
        ns = _stat_field(raw, "throttled_time", 1e-9)
        return ns if ns is not None else (_stat_field(raw, "throttled_usec", 1e-6) or 0.0)

    def threads(self) -> list[int]:
        """The group's live threads. The file is opened afresh each time: the kernel builds a
        task list when the file is opened and serves a kept descriptor that stale list."""
        if self.threads_file is None:
            return []
        try:
            with open(self.threads_file, "rb") as fh:
                return [int(t) for t in fh.read().split()]
        except (OSError, ValueError):
            return []

    def sample(self, states: bool = False) -> TaskSample | None:
        cpu = self.cpu_seconds()
        if cpu is None:
            return None
        tids = self.threads()
        times = self._reader.times(tids)
        runnable = runnable_threads(tids) if states else None
        transport = self._reader.transport(tids)
        return TaskSample(cpu, times, self.throttled_seconds(), runnable, transport)

    def close(self) -> None:
        for fd in self._fds.values():
            with contextlib.suppress(OSError):
                os.close(fd)
        self._fds.clear()
        self._reader.close()


def _stat_field(raw: str, key: str, scale: float) -> float | None:
    for line in raw.splitlines():
        name, _, value = line.partition(" ")
        if name == key:
            try:
                return int(value) * scale
            except ValueError:
                return None
    return None


def find_container_cgroup(container_id: str, parent: str | None = None) -> ContainerCgroup | None:
    """The cgroup files of container ``container_id`` (under ``parent`` or the engine's default;
    cgroup v1 or v2, the cgroupfs or the systemd driver)."""
    root = CGROUP_ROOT
    parents = [p.strip("/") for p in (parent, "docker", "system.slice") if p]
    for name in parents:
        for leaf in (container_id, f"docker-{container_id}.scope"):
            for cpuacct in ("cpuacct", "cpu,cpuacct"):  # v1
                usage = root / cpuacct / name / leaf / "cpuacct.usage"
                if usage.exists():
                    cpu_dir = root / "cpu" / name / leaf
                    if not cpu_dir.exists():
                        cpu_dir = usage.parent
                    return ContainerCgroup(
                        str(usage), _existing(cpu_dir / "cpu.stat"), _existing(cpu_dir / "tasks")
                    )
            directory = root / name / leaf  # v2
            if (directory / "cpu.stat").exists():
                return _v2_group(directory)
    return None


def _v2_group(directory: Path) -> ContainerCgroup:
    stat = directory / "cpu.stat"
    return ContainerCgroup(str(stat), str(stat), _existing(directory / "cgroup.threads"))


def _existing(path: Path) -> str | None:
    return str(path) if path.exists() else None


def block_device_for(path: str) -> str | None:
    """The whole-disk device (``/dev/vda``) holding ``path``, for the engine's I/O limits; None
    when it is not on a block device we can name (overlay, tmpfs, a path we cannot see)."""
    try:
        dev = os.stat(path).st_dev
    except OSError:
        return None
    major, minor = os.major(dev), os.minor(dev)
    if major == 0:
        return None
    sys_dir = Path(f"/sys/dev/block/{major}:{minor}")
    try:
        sys_dir = sys_dir.resolve()
        if (sys_dir / "partition").exists():
            sys_dir = sys_dir.parent
        for line in (sys_dir / "uevent").read_text().splitlines():
            if line.startswith("DEVNAME="):
                return "/dev/" + line.split("=", 1)[1]
    except OSError:
        return None
    return None
