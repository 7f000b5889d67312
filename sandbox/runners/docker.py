"""The Docker runner: one locked-down container per controller (DESIGN.md "Sandbox").

Every container gets: no network (``network_mode=none``), a read-only root, capped tmpfs /tmp and
/dev/shm, memory limit = memory+swap limit, a pids limit, a CPU quota on a 10 ms CFS period, all
capabilities dropped, ``no-new-privileges``, our seccomp profile (:mod:`sandbox.runners.seccomp`:
Docker's default minus io_uring, vsock and other kernel surface), uid 65534, ``--init`` (a real
PID 1 that forwards signals and reaps), only the environment we set, no log driver (we read
stdout/stderr through an attach stream ourselves, capped), ``core``/``nofile`` ulimits, and
labels for the reaper. For neighbours that cannot reach each other (issue 16): the cgroup parent
of all controllers with its weight and host-wide limits (:mod:`sandbox.runners.cgroups`), equal
CPU shares, block I/O limits on the engine's disk, and the cpuset of the episode's reserved core.
Per step the harness reads the container's CPU time, quota throttling and threads from its cgroup
(:meth:`DockerHandle.task_sample`).

Mounts: the submission read-only at ``/submission``; the controller's writable working directory
``/work`` is a per-controller host tmpfs (see :mod:`sandbox.runners.workdir`) holding a copy of the
submission and the ipc socket; for bare submissions our wrapper read-only at ``/opt/lbd`` (from
``spec.wrapper_dir``, a copy beside the unpacked submission, so it is a host path). Hidden
targets and baselines never enter the container: the simulator runs in the worker.

The exit is learnt from the end of the attach stream (about a millisecond after the process dies)
or, when reading stopped at the output cap, from a throttled state query (never otherwise while
an answer is awaited: a busy engine, e.g. one starting a neighbour's fork bomb, answers in tens
of milliseconds); ``OOMKilled`` is read from the engine before the container is removed.
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, Final

from sandbox.images import PYTHON_INTERPRETER
from sandbox.runners.base import (
    ControllerHandle,
    ExitInfo,
    LaunchSpec,
    ResourceLimits,
    Runner,
    RunnerError,
)
from sandbox.runners.cgroups import (
    ContainerCgroup,
    apply_parent,
    block_device_for,
    find_container_cgroup,
    parent_for,
)
from sandbox.runners.labels import container_labels, owner_container_label
from sandbox.runners.logs import LogBuffer
from sandbox.runners.reaper import Reaper
from sandbox.runners.seccomp import seccomp_option
from sandbox.runners.workdir import DEFAULT_TMPFS_ROOT, Workdir, create_workdir
from sandbox.timing import TaskSample
from sandbox.wrapper import WRAPPER_SCRIPT
from simulators import blas

__all__ = [
    "CFS_PERIOD_US",
    "CONTAINER_ENV",
    "CONTROLLER_UID",
    "SUBMISSION_IN_CONTAINER",
    "WORKDIR_IN_CONTAINER",
    "DockerRunner",
    "docker_client",
    "image_id",
    "runtime_problem",
]

log = logging.getLogger(__name__)

CONTROLLER_UID: Final = 65534
WORKDIR_IN_CONTAINER: Final = "/work"
SUBMISSION_IN_CONTAINER: Final = "/submission"
WRAPPER_IN_CONTAINER: Final = "/opt/lbd"
PYTHON_IN_IMAGE: Final = PYTHON_INTERPRETER.program[0]
CFS_PERIOD_US: Final = 10_000
#: every controller container's CPU weight (equal among them: each has its own reserved core)
CPU_SHARES: Final = 1024
#: the container environment, plus the pinned BLAS kernel (simulators.blas) of the worker's setting
CONTAINER_ENV: Final[Mapping[str, str]] = {
    "PATH": "/usr/local/bin:/usr/bin:/bin",
    "LANG": "C.UTF-8",
    "HOME": "/tmp",
    "PYTHONUNBUFFERED": "1",
    "PYTHONDONTWRITEBYTECODE": "1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "ORT_DISABLE_TELEMETRY": "1",
}
#: host threads gVisor's own kernel needs beside the controller's (measured: the scientific_stack
#: corpus case fails at 128 pids under runsc, runs at 256)
GVISOR_PIDS_ALLOWANCE: Final = 256
#: how often, at most, the engine is asked for a container's state while its output is not read
_STATE_POLL_S: Final = 0.5


def docker_client(timeout: float = 30.0) -> Any:
    """A Docker SDK client from the environment; raises :class:`RunnerError` if none answers."""
    try:
        import docker

        client = docker.from_env(timeout=int(timeout))
        client.ping()
    except Exception as exc:
        raise RunnerError(f"no Docker engine answers ({type(exc).__name__}: {exc})") from exc
    return client


def engine_runtimes(client: Any) -> dict[str, str]:
    """The engine's container runtimes: name -> program (``{"runc": "runc", ...}``)."""
    runtimes = client.info().get("Runtimes") or {}
    return {str(name): str((spec or {}).get("path", "")) for name, spec in runtimes.items()}


def runtime_problem(client: Any, runtime: str) -> str | None:
    """Why the engine cannot run containers with ``runtime`` (e.g. ``runsc``), or None."""
    try:
        known = engine_runtimes(client)
    except Exception as exc:
        return f"cannot ask the Docker engine for its runtimes ({type(exc).__name__}: {exc})"
    if runtime in known:
        return None
    return (
        f"the Docker engine has no runtime {runtime!r} (it has {', '.join(sorted(known)) or 'none'}); "
        f"register it (docs/operations.md, gVisor)"
    )


def image_id(client: Any, image: str) -> str | None:
    """The image's id (``sha256:...``, the digest of its config) or None when absent."""
    import docker.errors

    try:
        return str(client.images.get(image).id)
    except docker.errors.ImageNotFound:
        return None


class DockerRunner(Runner):
    """Starts controllers in hardened containers; reaps orphans at start, close and periodically."""

    name = "docker"
    isolated = True

    def __init__(
        self,
        *,
        client: Any | None = None,
        tmpfs_root: Path = DEFAULT_TMPFS_ROOT,
        reap: bool = True,
        reap_interval_s: float = 60.0,
        runtime: str | None = None,
    ) -> None:
        self._own_client = client is None
        self.client = client or docker_client()
        self.runtime = runtime
        #: gVisor's kernel (its Go runtime's threads) lives in the container's pids cgroup too
        self._pids_allowance = 0
        if runtime is not None:
            problem = runtime_problem(self.client, runtime)
            if problem is not None:
                if self._own_client:
                    self.client.close()
                raise RunnerError(problem)
            if Path(engine_runtimes(self.client)[runtime]).name == "runsc":
                self._pids_allowance = GVISOR_PIDS_ALLOWANCE
        self.tmpfs_root = tmpfs_root
        self._warnings: list[str] = []
        self._owner_container = owner_container_label(self.client)
        if os.geteuid() != 0:
            self._warnings.append(
                "the worker is not root: the controller's working directory is an ordinary "
                "folder, not a capped nosymfollow tmpfs"
            )
        try:
            info = self.client.info()
        except Exception:  # the engine answered a ping; its details are best effort
            info = {}
        self.cgroup_parent = parent_for(info.get("CgroupDriver"))
        self.disk = block_device_for(str(info.get("DockerRootDir") or "/var/lib/docker"))
        self._parent_state: dict[str, Any] | None = None
        self.reaper = Reaper(self.client, tmpfs_root) if reap else None
        if self.reaper is not None:
            self.reaper.reap_orphans()
            self.reaper.start_timer(reap_interval_s)

    def warnings(self) -> list[str]:
        return list(self._warnings)

    def describe(self, image: str | None = None) -> dict[str, Any]:
        out: dict[str, Any] = {"runner": self.name, "isolated": True}
        out["runtime"] = self.runtime or "default"
        out["seccomp"] = "lbd (Docker's default minus kernel surface)"
        if image is not None:
            out["image"] = image
            out["image_digest"] = image_id(self.client, image)
        try:
            version = self.client.version()
            out["engine"] = f"{version.get('Version')} (API {version.get('ApiVersion')})"
        except Exception:  # provenance is best effort; the run itself does not depend on it
            pass
        out["cgroup"] = self._parent_state or apply_parent(self.cgroup_parent)
        out["io_limited_device"] = self.disk
        return out

    def start(self, spec: LaunchSpec) -> ControllerHandle:
        if spec.image is None:
            raise RunnerError("the docker runner needs an image")
        root = self.tmpfs_root if os.geteuid() == 0 else None
        try:
            workdir = create_workdir(spec, root=root, uid=CONTROLLER_UID, tmpfs=True)
        except OSError as exc:
            raise RunnerError(f"cannot prepare the controller's working directory: {exc}") from exc
        try:
            container = self.client.containers.create(**self._create_args(spec, workdir))
        except Exception as exc:
            workdir.cleanup()
            raise RunnerError(f"cannot create the controller container: {exc}") from exc
        try:
            handle = DockerHandle(self.client, container, workdir, spec.limits, self.cgroup_parent)
            handle.start()
        except Exception as exc:
            _remove(container)
            workdir.cleanup()
            raise RunnerError(f"cannot start the controller container: {exc}") from exc
        if self._parent_state is None:  # the engine has made the parent by now
            self._parent_state = apply_parent(self.cgroup_parent)
        return handle

    def _create_args(self, spec: LaunchSpec, workdir: Workdir) -> dict[str, Any]:
        from docker.types import LogConfig, Mount, Ulimit

        limits = spec.limits
        interpreter = spec.interpreter or PYTHON_INTERPRETER
        if spec.layout == "bare":
            command = interpreter.argv(f"{WRAPPER_IN_CONTAINER}/{WRAPPER_SCRIPT.name}")
        else:
            command = interpreter.argv(spec.entry, spec.entry_args)
        mounts = [
            Mount(WORKDIR_IN_CONTAINER, str(workdir.path), type="bind", read_only=False),
            Mount(SUBMISSION_IN_CONTAINER, str(spec.submission), type="bind", read_only=True),
        ]
        if spec.layout == "bare":
            mounts.append(
                Mount(
                    WRAPPER_IN_CONTAINER,
                    str(spec.wrapper_dir or WRAPPER_SCRIPT.parent),
                    type="bind",
                    read_only=True,
                )
            )
        tmpfs_opts = "nosuid,nodev,noexec,mode=1777"
        return {
            "image": spec.image,
            # our entry, whatever the image's ENTRYPOINT and CMD say (an imported image has its own)
            "entrypoint": command[:1],
            "command": command[1:],
            "working_dir": WORKDIR_IN_CONTAINER,
            "user": f"{CONTROLLER_UID}:{CONTROLLER_UID}",
            "environment": {**CONTAINER_ENV, **spec.environment, **blas.pinned_environment()},
            "hostname": "controller",
            "network_mode": "none",
            "read_only": True,
            "tmpfs": {"/tmp": f"size={limits.tmp_bytes},{tmpfs_opts}"},
            "shm_size": limits.shm_bytes,
            "ipc_mode": "private",
            "mem_limit": limits.memory_bytes,
            "memswap_limit": limits.memory_bytes,
            "mem_swappiness": 0,
            "oom_score_adj": 1000,
            "pids_limit": limits.pids + self._pids_allowance,
            "cpu_period": CFS_PERIOD_US,
            "cpu_quota": max(1000, int(limits.cpus * CFS_PERIOD_US)),
            "cpu_shares": CPU_SHARES,
            "cgroup_parent": self.cgroup_parent,
            **({"cpuset_cpus": spec.cpuset} if spec.cpuset else {}),
            **self._io_limits(limits),
            "cap_drop": ["ALL"],
            "security_opt": ["no-new-privileges", seccomp_option()],
            "init": True,
            **({"runtime": self.runtime} if self.runtime else {}),
            "privileged": False,
            "log_config": LogConfig(type="none"),
            "ulimits": [
                Ulimit(name="core", soft=0, hard=0),
                Ulimit(name="nofile", soft=limits.open_files, hard=limits.open_files),
            ],
            "mounts": mounts,
            "labels": container_labels(spec, self._owner_container),
            "stdin_open": False,
            "tty": False,
            "auto_remove": False,
            "detach": True,
        }

    def _io_limits(self, limits: ResourceLimits) -> dict[str, Any]:
        if self.disk is None:
            return {}
        return {
            "device_read_bps": [{"Path": self.disk, "Rate": limits.io_read_bps}],
            "device_read_iops": [{"Path": self.disk, "Rate": limits.io_read_iops}],
            "device_write_bps": [{"Path": self.disk, "Rate": limits.io_write_bps}],
        }

    def close(self) -> None:
        if self.reaper is not None:
            self.reaper.stop_timer()
            self.reaper.reap_orphans()
        if self._own_client:
            self.client.close()


class DockerHandle(ControllerHandle):
    def __init__(
        self,
        client: Any,
        container: Any,
        workdir: Workdir,
        limits: ResourceLimits,
        cgroup_parent: str | None = None,
    ):
        self.client = client
        self.container = container
        self.workdir = workdir
        self.socket_path = workdir.socket_path
        self.log = LogBuffer(limits.log_tail_bytes, limits.log_read_bytes)
        self._exit: ExitInfo | None = None
        self._last_state_poll = 0.0
        self._parent = cgroup_parent
        self._cgroup: ContainerCgroup | None = None
        self._cpu = 0.0
        self._lock = threading.Lock()
        self._stopped = False
        self._pump: threading.Thread | None = None
        self._stream: Any = None
        self.cheap_cpu = False

    def start(self) -> None:
        stream = self.container.attach(stdout=True, stderr=True, stream=True, logs=False)
        self._stream = stream
        self._pump = self.log.start_pump(_as_chunks(stream), name=f"log-{self.container.id[:12]}")
        self.container.start()
        self._cgroup = find_container_cgroup(self.container.id, self._parent)
        self.cheap_cpu = self._cgroup is not None

    def poll_exit(self) -> ExitInfo | None:
        if self._exit is not None:
            return self._exit
        now = time.monotonic()
        if not self.log.eof.is_set() and (
            not self.log.capped or now - self._last_state_poll < _STATE_POLL_S
        ):
            # The stream ends when the container does; the engine is asked only once we stopped
            # reading it (output cap), and then at most every _STATE_POLL_S: a call to a busy
            # engine in the middle of an answer's wait would stall the harness.
            return None
        self._last_state_poll = now
        try:
            self.container.reload()
        except Exception:
            return None
        state = self.container.attrs.get("State", {})
        if state.get("Status") in ("exited", "dead") or (
            self.log.eof.is_set() and not state.get("Running", False)
        ):
            self._read_cpu()
            self._exit = ExitInfo(
                exit_code=int(state.get("ExitCode", -1)), oom_killed=bool(state.get("OOMKilled"))
            )
            return self._exit
        return None

    def _read_cpu(self) -> None:
        """Update the CPU time from the cgroup (one ``pread`` of a file kept open: ~5 us)."""
        if self._cgroup is None:
            return
        cpu = self._cgroup.cpu_seconds()
        if cpu is not None:
            self._cpu = max(self._cpu, cpu)

    def cpu_seconds(self) -> float | None:
        with self._lock:
            if not self._stopped:
                self._read_cpu()
            return self._cpu if self._cgroup is not None else None

    def task_sample(self, states: bool = False) -> TaskSample | None:
        with self._lock:
            if self._stopped or self._cgroup is None:
                return None
            return self._cgroup.sample(states)

    def stop(self) -> ExitInfo | None:
        with self._lock:
            if self._stopped:
                return self._exit
            self._stopped = True
            self._read_cpu()
        try:
            if self._exit is None and not self.log.eof.is_set():
                # Still running. Close our end of the output stream first: a controller blocked
                # on a full stdout (we stopped reading at the cap) would otherwise keep the
                # engine's copy of its stream, and with it kill and remove, waiting.
                self._close_stream()
            with contextlib.suppress(Exception):  # it may have exited already
                self.container.kill()
            self.container.wait(timeout=10)
            self.container.reload()
            state = self.container.attrs.get("State", {})
            if self._exit is None:
                self._exit = ExitInfo(
                    exit_code=int(state.get("ExitCode", -1)),
                    oom_killed=bool(state.get("OOMKilled")),
                    signal=9 if state.get("ExitCode") == 137 else None,
                )
        except Exception as exc:
            log.warning("could not read the final state of %s: %s", self.container.id[:12], exc)
        finally:
            if self._pump is not None:
                self._pump.join(timeout=2)
            self._close_stream()
            _remove(self.container)
            if self._cgroup is not None:
                self._cgroup.close()
            self.workdir.cleanup()
        return self._exit

    def _close_stream(self) -> None:
        if self._stream is not None:
            with contextlib.suppress(Exception):
                self._stream.close()


def _remove(container: Any) -> None:
    try:
        container.remove(force=True)
    except Exception as exc:  # the reaper will retry
        log.warning("could not remove container %s: %s", getattr(container, "id", "?")[:12], exc)


def _as_chunks(stream: Any) -> Iterator[bytes]:
    for chunk in stream:
        if isinstance(chunk, bytes):
            yield chunk
