"""An evaluation's scratch directory: the unpacked submission and our wrapper, private to the worker.

It is made with mode 0700, so no other user of the host can read the participant's code: the
controller's container still sees what it needs, because a bind mount is entered at its own
directory (``scratch/submission``, ``scratch/wrapper``, readable by the container's uid) and never
through the scratch directory above it.

The evaluation removes it when it ends. A worker killed before that (kill -9, an OOM kill, a lost
machine) leaves it behind, so every evaluation first removes the scratch directories of owners
that are gone. The name says who the owner is: ``lbd-robo-<pid>.<start time>.<host tag>-<random>``
(the start time makes a reused pid harmless; the host tag keeps a worker from judging the
processes of another machine or container that shares the directory). Directories named before
owners were recorded, and those of other hosts, are removed once older than :data:`MAX_AGE_S`,
far beyond any evaluation's deadline.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import shutil
import socket
import stat
import tempfile
import time
from pathlib import Path
from typing import Final

from sandbox.runners.labels import process_start_time

__all__ = [
    "MAX_AGE_S",
    "PREFIX",
    "create_scratch",
    "host_tag",
    "owner_prefix",
    "remove_scratch",
    "stale_scratch",
]

log = logging.getLogger(__name__)

PREFIX: Final = "lbd-robo-"
#: a scratch directory whose owner cannot be judged is removed when it is older than this
MAX_AGE_S: Final = 24 * 3600.0
_OWNED = re.compile(r"lbd-robo-(\d+)\.(\d+)\.([0-9a-f]{8})-")
#: what ``tempfile.mkdtemp(prefix="lbd-robo-")`` named them before owners were recorded
_LEGACY = re.compile(r"lbd-robo-[a-z0-9_]{8}")


def host_tag() -> str:
    """Eight hex digits naming this host (or container): its hostname, hashed."""
    return hashlib.sha256(socket.gethostname().encode()).hexdigest()[:8]


def owner_prefix(pid: int | None = None) -> str:
    """The name prefix of scratch directories made by process ``pid`` (default: this one)."""
    pid = os.getpid() if pid is None else pid
    return f"{PREFIX}{pid}.{process_start_time(pid) or 0}.{host_tag()}-"


def create_scratch(parent: Path | None = None) -> Path:
    """A new private (0700) scratch directory under ``parent`` (default ``$TMPDIR``), after
    removing those that crashed workers left there."""
    base = Path(parent) if parent is not None else Path(tempfile.gettempdir())
    reap_stale_scratch(base)
    return Path(tempfile.mkdtemp(prefix=owner_prefix(), dir=base))


def stale_scratch(parent: Path, *, now: float | None = None) -> list[Path]:
    """Scratch directories under ``parent`` of this user whose owner is gone (see module doc)."""
    now = time.time() if now is None else now
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return []
    mine, uid = host_tag(), os.geteuid()
    # without /proc nobody's liveness can be told: judge by age alone
    can_judge = process_start_time(os.getpid()) is not None
    out = []
    for entry in entries:
        if not entry.name.startswith(PREFIX):
            continue
        try:
            st = entry.stat(follow_symlinks=False)
        except OSError:
            continue
        if not stat.S_ISDIR(st.st_mode) or st.st_uid != uid:
            continue  # a symlink, a file, someone else's: not ours to remove
        match = _OWNED.match(entry.name)
        if match is None and not _LEGACY.fullmatch(entry.name):
            continue  # another tool's directory that happens to share the prefix
        if can_judge and match is not None and match.group(3) == mine:
            pid, start = int(match.group(1)), match.group(2)
            if process_start_time(pid) != start:
                out.append(Path(entry.path))
        elif now - st.st_mtime > MAX_AGE_S:
            out.append(Path(entry.path))
    return out


def reap_stale_scratch(parent: Path) -> int:
    """Remove the stale scratch directories under ``parent``; returns how many."""
    count = 0
    for path in stale_scratch(parent):
        shutil.rmtree(path, ignore_errors=True)
        if not path.exists():
            count += 1
            log.warning("removed the scratch directory %s of a worker that is gone", path)
    return count


def remove_scratch(path: Path) -> None:
    """Remove an evaluation's own scratch directory (never follows links)."""
    shutil.rmtree(path, ignore_errors=True)
