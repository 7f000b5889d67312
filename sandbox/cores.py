"""Reserved cores for timed episodes, allocated host-wide (issue 16, item 4).

A timed episode is one controller container and the harness process that drives it; they take
turns (the harness waits while the controller computes, the controller waits while the simulator
steps), so they share one core, and that core runs no other episode. Every process on the machine
that runs episodes (each worker process, each ``lbd score robo``) takes its cores from the same
place: one lock file per core in a host-wide directory (default ``/run/lbd-cores``; the compose
workers bind-mount the host's), held with ``flock(2)`` for as long as the episode runs. The
kernel drops a lock when its holder dies, so a killed worker never keeps a core. When every
reserved core is taken, a new episode waits for one.

Which cores: the ``reserved`` setting, by default every online core but cpu 0 when there are
more than two (the rest is where the API, CHEM scoring and the worker's bookkeeping run:
:func:`leave_reserved`), and every core on machines with one or two. ``none`` turns reservation
off (episodes then run unpinned, as many at once as asked).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import logging
import os
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

__all__ = [
    "DEFAULT_LOCK_DIR",
    "CoreLease",
    "CorePlan",
    "CoreWaitCancelledError",
    "acquire",
    "default_reserved",
    "leave_reserved",
    "lock_directory",
    "parse_cpu_list",
    "try_acquire",
]

log = logging.getLogger(__name__)

DEFAULT_LOCK_DIR: Final = Path("/run/lbd-cores")
#: how often a waiting episode tries the locks again
POLL_S: Final = 0.05


def parse_cpu_list(text: str) -> tuple[int, ...]:
    """``"0-2,5"`` -> ``(0, 1, 2, 5)`` (the kernel's cpu list format); ValueError if malformed."""
    cpus: set[int] = set()
    for part in text.replace(" ", "").split(","):
        if not part:
            continue
        first, sep, last = part.partition("-")
        if not first.isdigit() or (sep and not last.isdigit()):
            raise ValueError(f"not a cpu list: {text!r} (expected e.g. 1-3,5)")
        lo, hi = int(first), int(last) if sep else int(first)
        if hi < lo:
            raise ValueError(f"not a cpu list: {text!r} ({part}: end before start)")
        cpus.update(range(lo, hi + 1))
    return tuple(sorted(cpus))


def online_cpus() -> tuple[int, ...]:
    """The host's online cpus (their numbers, which lock files are named by)."""
    try:
        return parse_cpu_list(Path("/sys/devices/system/cpu/online").read_text().strip())
    except (OSError, ValueError):
        return tuple(range(os.cpu_count() or 1))


def default_reserved(cpus: Iterable[int]) -> tuple[int, ...]:
    """All cores but the first where there are more than two; all of them otherwise."""
    ordered = tuple(sorted(cpus))
    return ordered[1:] if len(ordered) > 2 else ordered


@dataclass(frozen=True)
class CorePlan:
    """Which cores timed episodes get and where their locks live. ``reserved == ()``: none."""

    reserved: tuple[int, ...]
    lock_dir: Path = DEFAULT_LOCK_DIR
    #: cpus of the machine (default: the online ones)
    cpus: tuple[int, ...] = field(default_factory=online_cpus)

    @classmethod
    def from_setting(cls, value: str = "auto", lock_dir: Path | str | None = None) -> CorePlan:
        """``auto`` (the default rule), ``none`` (no reservation) or a cpu list such as ``1-3``."""
        cpus = online_cpus()
        text = value.strip().lower()
        if text == "auto":
            reserved = default_reserved(cpus)
        elif text == "none":
            reserved = ()
        else:
            reserved = parse_cpu_list(text)
            unknown = sorted(set(reserved) - set(cpus))
            if unknown or not reserved:
                raise ValueError(
                    f"reserved cores {value!r}: {unknown or 'none'} not among the online cpus "
                    f"{','.join(map(str, cpus))}"
                )
        return cls(reserved, Path(lock_dir) if lock_dir else DEFAULT_LOCK_DIR, cpus)

    @property
    def enabled(self) -> bool:
        return bool(self.reserved)

    def unreserved(self) -> tuple[int, ...]:
        return tuple(c for c in self.cpus if c not in self.reserved)

    def describe(self) -> dict[str, Any]:
        return {
            "reserved": list(self.reserved),
            "unreserved": list(self.unreserved()),
            "lock_dir": str(self.lock_dir),
        }


class CoreLease:
    """One reserved core, held until :meth:`release` (or the holder's death)."""

    def __init__(self, core: int, path: Path, fd: int, waited_s: float) -> None:
        self.core = core
        self.path = path
        self._fd: int | None = fd
        self.waited_s = waited_s

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> CoreLease:
        return self

    def __exit__(self, *_: object) -> None:
        self.release()


class CoreWaitCancelledError(Exception):
    """The evaluation was cancelled while it waited for a core."""


def lock_directory(plan: CorePlan) -> Path:
    """The plan's lock directory, created world-writable (sticky) when missing. A user who may
    not create it gets a per-machine fallback in the temporary directory, with a warning: then
    only processes using that same fallback share the allocation."""
    path = plan.lock_dir
    try:
        path.mkdir(mode=0o1777, parents=True, exist_ok=True)
        with contextlib.suppress(OSError):
            if path.stat().st_uid == os.geteuid():
                path.chmod(0o1777)
        if os.access(path, os.W_OK | os.X_OK):
            return path
    except OSError:
        pass
    fallback = Path(tempfile.gettempdir()) / "lbd-cores"
    log.warning("cannot use %s for core locks; using %s (not shared with the host)", path, fallback)
    fallback.mkdir(mode=0o1777, exist_ok=True)
    with contextlib.suppress(OSError):
        if fallback.stat().st_uid == os.geteuid():
            fallback.chmod(0o1777)
    return fallback


def _open_lock(directory: Path, core: int) -> int:
    path = directory / f"cpu{core}.lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
    with contextlib.suppress(OSError):
        if os.fstat(fd).st_uid == os.geteuid():
            os.fchmod(fd, 0o666)  # anyone's episodes may take it, whatever our umask
    return fd


def try_acquire(plan: CorePlan, prefer: int = 0) -> CoreLease | None:
    """A free reserved core now, or None. ``prefer`` rotates where the search starts (so the
    jobs of one evaluation spread over the cores)."""
    directory = lock_directory(plan)
    cores = plan.reserved
    for i in range(len(cores)):
        core = cores[(prefer + i) % len(cores)]
        fd = _open_lock(directory, core)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                continue
            raise
        return CoreLease(core, directory / f"cpu{core}.lock", fd, 0.0)
    return None


def acquire(
    plan: CorePlan,
    *,
    prefer: int = 0,
    should_stop: Callable[[], bool] = lambda: False,
    poll_s: float = POLL_S,
) -> CoreLease:
    """Wait for a free reserved core; raises :class:`CoreWaitCancelledError` when ``should_stop``."""
    if not plan.enabled:
        raise ValueError("no cores are reserved")
    started = time.monotonic()
    while True:
        lease = try_acquire(plan, prefer)
        if lease is not None:
            lease.waited_s = time.monotonic() - started
            return lease
        if should_stop():
            raise CoreWaitCancelledError("the evaluation was cancelled while it waited for a core")
        time.sleep(poll_s)


def leave_reserved(plan: CorePlan) -> tuple[int, ...] | None:
    """Move the calling process (its threads, and those and the processes it starts later) off
    the reserved cores, where there are others; returns the cpus it now runs on, or None if
    unchanged. The API, CHEM scoring and a worker's bookkeeping call it at start; a timed
    episode's job process then takes its own core (:func:`acquire`)."""
    rest = plan.unreserved()
    if not plan.enabled or not rest:
        return None
    try:
        os.sched_setaffinity(0, rest)
    except OSError as exc:
        log.warning("could not move off the reserved cores %s: %s", plan.reserved, exc)
        return None
    with contextlib.suppress(OSError):  # threads that already exist (imports start some)
        for tid in os.listdir(f"/proc/{os.getpid()}/task"):
            with contextlib.suppress(OSError):
                os.sched_setaffinity(int(tid), rest)
    return rest
