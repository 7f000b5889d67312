"""The local runner: the controller as a subprocess of the worker. For development and tests.

It does NOT isolate the controller, and says so (a warning in every result, and on the log).
Where bubblewrap (``bwrap``) is installed the controller runs in fresh namespaces without
network, with a private /tmp and the competition bundle hidden, and without capabilities; even
then there are no memory, CPU or process limits beyond a few rlimits (``prlimit``). Use
``--runner docker`` for anything you did not write yourself.

The interpreter is the worker's own (``sys.executable``): the controller sees the worker's
libraries, not a runner image's. Its threads' times, for the split of each answer into own and
platform time, come from its process tree (:class:`ProcessTree`).
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any, Literal

from sandbox.runners.base import (
    ControllerHandle,
    ExitInfo,
    LaunchSpec,
    ResourceLimits,
    Runner,
    RunnerError,
)
from sandbox.runners.logs import LogBuffer
from sandbox.runners.workdir import Workdir, create_workdir
from sandbox.timing import TaskSample, ThreadReader, runnable_threads
from sandbox.wrapper import WRAPPER_SCRIPT
from simulators import blas

__all__ = ["SCRATCH_DIRS", "LocalRunner", "ProcessTree"]

log = logging.getLogger(__name__)

NOT_ISOLATED = (
    "the local runner does NOT isolate the controller: it runs on this machine with the "
    "worker's user, files and libraries; use --runner docker for untrusted code"
)
#: environment of the controller process (nothing is inherited from the worker)
BASE_ENV = {
    "PATH": "/usr/local/bin:/usr/bin:/bin",
    "LANG": "C.UTF-8",
    "PYTHONUNBUFFERED": "1",
    "PYTHONDONTWRITEBYTECODE": "1",
    "PYTHONNOUSERSITE": "1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}
Sandboxing = Literal["auto", "bwrap", "none"]
#: directories bwrap replaces with empty tmpfs mounts inside the sandbox
SCRATCH_DIRS: tuple[Path, ...] = (Path("/tmp"), Path("/var/tmp"), Path("/run"))


class LocalRunner(Runner):
    """Subprocess backend; ``sandboxing="auto"`` uses bubblewrap when it is installed."""

    name = "local"
    isolated = False

    def __init__(
        self,
        *,
        python: str | None = None,
        sandboxing: Sandboxing = "auto",
        hide: Sequence[Path] = (),
    ) -> None:
        self.python = python or sys.executable
        self.bwrap = shutil.which("bwrap") if sandboxing != "none" else None
        if sandboxing == "bwrap" and self.bwrap is None:
            raise RunnerError("bubblewrap (bwrap) is not installed")
        self.hide = tuple(hide)
        self.prlimit = shutil.which("prlimit")
        _warn_once()

    def warnings(self) -> list[str]:
        extra = (
            " (bubblewrap hides the network and the bundle, but nothing limits memory or CPU)"
            if self.bwrap
            else " (bubblewrap is not installed: not even the network is hidden)"
        )
        return [NOT_ISOLATED + extra]

    def describe(self, image: str | None = None) -> dict[str, Any]:
        return {
            "runner": self.name,
            "isolated": False,
            "bubblewrap": bool(self.bwrap),
            "python": self.python,
            "python_version": sys.version.split()[0],
        }

    def start(self, spec: LaunchSpec) -> ControllerHandle:
        if spec.interpreter is not None and spec.interpreter.runtime != "python":
            raise RunnerError(
                f"the local runner runs Python controllers only; this one needs "
                f"{spec.interpreter.runtime} (use the docker runner and its runner image)"
            )
        workdir = create_workdir(spec, root=None, uid=None, tmpfs=False)
        try:
            argv = self._argv(spec, workdir)
            env = {**BASE_ENV, **blas.pinned_environment(), "HOME": str(workdir.path)}
            proc = subprocess.Popen(
                argv,
                cwd=workdir.path,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                close_fds=True,
            )
        except BaseException:
            workdir.cleanup()
            raise
        return LocalHandle(proc, workdir, spec.limits)

    def _argv(self, spec: LaunchSpec, workdir: Workdir) -> list[str]:
        if spec.layout == "bare":
            script = [str(WRAPPER_SCRIPT)]
        else:
            script = [str(workdir.path / spec.entry), *spec.entry_args]
        argv = [self.python, "-u", *script]
        limits = spec.limits
        if self.prlimit:
            fsize = spec.unpacked_bytes + limits.workdir_extra_bytes
            argv = [
                self.prlimit,
                "--core=0",
                f"--fsize={fsize}",
                f"--data={limits.memory_bytes}",
                f"--nofile={limits.open_files}",
                "--",
                *argv,
            ]
        if self.bwrap:
            argv = [*self._bwrap_prefix(workdir), *argv]
        return argv

    def _bwrap_prefix(self, workdir: Workdir) -> list[str]:
        assert self.bwrap is not None
        prefix = [
            self.bwrap,
            "--die-with-parent",
            "--unshare-all",
            "--ro-bind", "/", "/",
            "--dev", "/dev",
            "--proc", "/proc",
        ]  # fmt: skip
        for scratch in SCRATCH_DIRS:
            prefix += ["--tmpfs", str(scratch)]
        # What the controller runs with must stay visible even when it lives in a scratch
        # directory (a checkout and its .venv under /tmp, as in a CI clone).
        for path in self._runtime_paths():
            prefix += ["--ro-bind", str(path), str(path)]
        for path in self.hide:
            if path.exists():
                prefix += ["--tmpfs", str(path)]
        prefix += ["--bind", str(workdir.path), str(workdir.path), "--chdir", str(workdir.path)]
        if os.geteuid() == 0:
            prefix += ["--cap-drop", "ALL"]
        return prefix

    def _runtime_paths(self) -> list[Path]:
        """Interpreter prefixes and our wrapper that lie under a scratch dir bwrap empties."""
        wanted = {
            Path(sys.prefix),
            Path(sys.base_prefix),
            Path(self.python).parent.parent,
            Path(self.python).resolve().parent.parent,
            WRAPPER_SCRIPT.resolve().parent,
        }
        out = []
        for path in sorted(wanted):
            if path.exists() and any(path.is_relative_to(s) for s in SCRATCH_DIRS):
                out.append(path)
        return out


_warned: list[bool] = []


def _warn_once() -> None:
    if not _warned:
        _warned.append(True)
        log.warning("%s", NOT_ISOLATED)


class LocalHandle(ControllerHandle):
    def __init__(self, proc: subprocess.Popen[bytes], workdir: Workdir, limits: ResourceLimits):
        self.proc = proc
        self.workdir = workdir
        self.socket_path = workdir.socket_path
        self.log = LogBuffer(limits.log_tail_bytes, limits.log_read_bytes)
        assert proc.stdout is not None
        self._pump = self.log.start_pump(_chunks(proc.stdout), name=f"log-{proc.pid}")
        self._cpu = 0.0
        self._lock = threading.Lock()
        self._stopped = False
        self._tree = ProcessTree(proc.pid)
        self.cheap_cpu = True

    def task_sample(self, states: bool = False) -> TaskSample | None:
        with self._lock:
            if self._stopped:
                return None
            return self._tree.sample(states)

    def poll_exit(self) -> ExitInfo | None:
        code = self.proc.poll()
        if code is None:
            return None
        if code < 0:
            return ExitInfo(exit_code=None, signal=-code)
        return ExitInfo(exit_code=code)

    def cpu_seconds(self) -> float | None:
        with self._lock:
            if not self._stopped:
                measured = _session_cpu_seconds(self.proc.pid)
                if measured is not None:
                    self._cpu = max(self._cpu, measured)
            return self._cpu

    def stop(self) -> ExitInfo | None:
        self.cpu_seconds()
        with self._lock:
            if self._stopped:
                return self.poll_exit()
            self._stopped = True
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self._pump.join(timeout=2)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        self._tree.close()
        self.workdir.cleanup()
        return self.poll_exit()


def _chunks(stream: IO[bytes]) -> Iterator[bytes]:
    fd = stream.fileno()
    while True:
        chunk = os.read(fd, 1 << 16)
        if not chunk:
            return
        yield chunk


class ProcessTree:
    """The threads of a process and of its descendants, found through ``/proc/PID/task/TID/
    children`` (cheap enough for every step). CPU and run-queue times of threads that exited are
    kept, so the sums never go back."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self._last: dict[int, tuple[float, float]] = {}
        self._reader = ThreadReader()

    def tids(self) -> list[int]:
        out: list[int] = []
        pending = [self.pid]
        seen: set[int] = set()
        while pending:
            pid = pending.pop()
            if pid in seen:
                continue
            seen.add(pid)
            try:
                tasks = os.listdir(f"/proc/{pid}/task")
            except OSError:
                continue
            for tid in tasks:
                out.append(int(tid))
                try:
                    with open(f"/proc/{pid}/task/{tid}/children", "rb") as fh:
                        pending += [int(c) for c in fh.read().split()]
                except OSError:
                    continue
        return out

    def sample(self, states: bool = False) -> TaskSample:
        tids = self.tids()
        live = self._reader.times(tids)
        self._last.update(live)
        cpu = sum(c for c, _ in self._last.values())
        runnable = runnable_threads(tids) if states else None
        return TaskSample(cpu, live, 0.0, runnable, self._reader.transport(tids))

    def close(self) -> None:
        self._reader.close()


_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _session_cpu_seconds(sid: int) -> float | None:
    """utime + stime (and reaped children's) of every process in session ``sid``, from /proc."""
    total = 0
    found = False
    try:
        entries = os.listdir("/proc")
    except OSError:
        return None
    for entry in entries:
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as fh:
                raw = fh.read()
        except OSError:
            continue
        fields = raw[raw.rfind(b")") + 2 :].split()
        if len(fields) < 15 or int(fields[3]) != sid:
            continue
        found = True
        total += sum(int(v) for v in fields[11:15])
    return total / _CLK_TCK if found else None
