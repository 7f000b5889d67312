"""The runner interface: start one controller process, watch it, read its output, stop it.

A :class:`Runner` starts a :class:`ControllerHandle` from a :class:`LaunchSpec`. The controller
binds the 2021 protocol's REP socket at ``handle.socket_path`` (its working directory's ``socket``);
the harness connects to ``handle.endpoint``. Backends: ``docker`` (isolated, production) and
``local`` (a subprocess, for development; not isolated). Both give the controller a writable copy
of the submission as its working directory, capture its stdout/stderr with a cap, report its exit
(and whether it was OOM-killed) and its CPU time.
"""

from __future__ import annotations

import dataclasses
import time
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from sandbox.images import Interpreter
from sandbox.runners.logs import LogBuffer
from sandbox.submission import Layout
from sandbox.timing import TaskSample

__all__ = [
    "SERVER_CAPS",
    "SOCKET_NAME",
    "ControllerHandle",
    "ExitInfo",
    "LaunchSpec",
    "ResourceLimits",
    "Runner",
    "RunnerError",
]

SOCKET_NAME: Final = "socket"


@dataclass(frozen=True)
class ResourceLimits:
    """What one controller may use. The server applies its caps with :meth:`capped`."""

    memory_bytes: int = 1 << 30  # RAM, and RAM + swap (no swap)
    pids: int = 128  # processes and threads (BLAS/onnxruntime threads need headroom)
    cpus: float = 1.0  # CFS quota, 10 ms period
    tmp_bytes: int = 32 << 20  # tmpfs /tmp
    shm_bytes: int = 16 << 20  # /dev/shm
    #: the writable copy of the submission may grow by this much (and by this many inodes)
    workdir_extra_bytes: int = 32 << 20
    workdir_extra_inodes: int = 1024
    log_tail_bytes: int = 64 << 10  # what is kept of stdout/stderr (the end)
    #: stop reading output beyond this (the controller then blocks on write, hurting only itself)
    log_read_bytes: int = 32 << 20
    open_files: int = 1024
    #: block I/O of the container on the engine's disk (its root is read-only and its writable
    #: places are tmpfs, so this bounds reading the image and anything that reaches the disk)
    io_read_bps: int = 128 << 20
    io_read_iops: int = 4000
    io_write_bps: int = 32 << 20

    def capped(self, caps: ResourceLimits) -> ResourceLimits:
        """Each limit no larger than the server-side cap in ``caps``."""
        values: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            values[f.name] = min(getattr(self, f.name), getattr(caps, f.name))
        return ResourceLimits(**values)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


#: Hard upper bounds whatever a caller asks for (the server's settings may lower them).
SERVER_CAPS = ResourceLimits(
    memory_bytes=4 << 30,
    pids=512,
    cpus=2.0,
    tmp_bytes=256 << 20,
    shm_bytes=64 << 20,
    workdir_extra_bytes=256 << 20,
    workdir_extra_inodes=8192,
    log_tail_bytes=1 << 20,
    log_read_bytes=256 << 20,
    open_files=4096,
    io_read_bps=1 << 30,
    io_read_iops=20000,
    io_write_bps=256 << 20,
)


@dataclass(frozen=True)
class LaunchSpec:
    """One controller to start: which submission, how to run it, under which limits."""

    submission: Path  # the unpacked folder holding the entry point; never written to
    layout: Layout
    entry: str  # the script, relative to the submission folder (2021 layout)
    entry_args: tuple[str, ...]
    limits: ResourceLimits
    run_id: str  # shared by every controller of one evaluation (container labels)
    job: int  # which of the evaluation's parallel controllers
    deadline: float  # epoch seconds after which any reaper may remove the controller
    image: str | None = None  # docker image reference; ignored by the local runner
    unpacked_bytes: int = 0
    files: int = 0
    #: CPUs the controller is pinned to (e.g. "1", its reserved core, shared with its harness
    #: process only); None: any
    cpuset: str | None = None
    #: a folder holding our wrapper script, on a path the Docker engine can bind-mount (a worker
    #: that itself runs in a container has its package on no host path); None: the package's
    wrapper_dir: Path | None = None
    #: folders of the submission (each an inode of the working directory, like each file)
    folders: int = 0
    #: how the image runs the entry (the runner's own Python when None); the image's
    #: ENTRYPOINT and CMD are never used
    interpreter: Interpreter | None = None
    #: the profile's additions to the container environment (R's paths, an import's settings)
    environment: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class ExitInfo:
    """How a controller ended. ``oom_killed`` is read from the engine, whatever the exit code."""

    exit_code: int | None
    oom_killed: bool = False
    signal: int | None = None

    def describe(self) -> str:
        if self.oom_killed:
            return "killed for exceeding its memory limit"
        if self.signal is not None:
            return f"killed by signal {self.signal}"
        return f"exited with code {self.exit_code}"


class ControllerHandle(ABC):
    """A started controller. ``stop`` is idempotent and releases everything it holds."""

    socket_path: Path
    log: LogBuffer
    #: whether ``cpu_seconds`` is cheap enough (a cgroup file read) to call on every step
    cheap_cpu: bool = False

    @property
    def endpoint(self) -> str:
        return f"ipc://{self.socket_path}"

    @abstractmethod
    def poll_exit(self) -> ExitInfo | None:
        """The exit, once the controller has exited; ``None`` while it runs. Cheap."""

    def wait_exit(self, timeout: float) -> ExitInfo | None:
        """Wait up to ``timeout`` s for an exit (used after a dropped connection)."""
        end = time.monotonic() + timeout
        while True:
            info = self.poll_exit()
            if info is not None or time.monotonic() >= end:
                return info
            time.sleep(0.02)

    @abstractmethod
    def cpu_seconds(self) -> float | None:
        """CPU time the controller used so far (all its processes), if it can be measured."""

    def task_sample(self, states: bool = False) -> TaskSample | None:
        """The controller's threads' cumulative CPU and run-queue times now (cheap: called a few
        times per step), with which of them are runnable if ``states``; None when this runner
        cannot measure them."""
        return None

    @abstractmethod
    def stop(self) -> ExitInfo | None:
        """Kill the controller (no grace: a hostile one ignores SIGTERM) and clean up."""


class Runner(ABC):
    """A backend that starts controllers."""

    name: str
    #: whether the controller is isolated from the host (network, files, other submissions)
    isolated: bool

    @abstractmethod
    def start(self, spec: LaunchSpec) -> ControllerHandle:
        """Start a controller; raises :class:`RunnerError` when the platform cannot."""

    def describe(self, image: str | None = None) -> dict[str, Any]:
        """Provenance: the runner, its isolation and (docker) the image digest."""
        return {"runner": self.name, "isolated": self.isolated}

    def warnings(self) -> list[str]:
        """Things the participant or operator should know about this runner (e.g. no isolation)."""
        return []

    def close(self) -> None:  # noqa: B027 - optional hook, most runners hold nothing
        """Release what the runner holds (and reap what it started)."""


class RunnerError(RuntimeError):
    """The platform could not start or watch a controller (a ``platform_error``, retried)."""
