"""Labels on every controller container, so that a reaper can find and judge orphans.

``lbd.sandbox=1`` marks ours; ``lbd.run`` groups one evaluation's containers; ``lbd.host`` and
``lbd.owner`` (``pid:start-time`` of the process that started it, robust to pid reuse) tell whether
the owner still lives; ``lbd.deadline`` (epoch seconds) is when anyone may remove it regardless. When the worker itself runs
in a container of the same engine (the compose ``worker`` service), ``lbd.owner-container``
(``<container id>@<StartedAt>``) lets a reaper in any other container judge the owner too: the
owner is gone when that container is gone, stopped, or was restarted since.
"""

from __future__ import annotations

import os
import re
import socket
from typing import Any, Final

from sandbox.runners.base import LaunchSpec

__all__ = [
    "LABEL_DEADLINE",
    "LABEL_HOST",
    "LABEL_OWNER",
    "LABEL_OWNER_CONTAINER",
    "LABEL_RUN",
    "LABEL_SANDBOX",
    "SANDBOX_FILTER",
    "container_incarnation",
    "container_labels",
    "own_container_id",
    "owner_alive",
    "owner_container_label",
    "owner_token",
    "process_start_time",
]

LABEL_SANDBOX: Final = "lbd.sandbox"
LABEL_RUN: Final = "lbd.run"
LABEL_JOB: Final = "lbd.job"
LABEL_HOST: Final = "lbd.host"
LABEL_OWNER: Final = "lbd.owner"
LABEL_DEADLINE: Final = "lbd.deadline"
LABEL_OWNER_CONTAINER: Final = "lbd.owner-container"
SANDBOX_FILTER: Final = {"label": f"{LABEL_SANDBOX}=1"}


def process_start_time(pid: int) -> str | None:
    """Field 22 of /proc/<pid>/stat (clock ticks since boot), or None if the process is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            raw = fh.read()
    except OSError:
        return None
    fields = raw[raw.rfind(b")") + 2 :].split()
    return fields[19].decode() if len(fields) > 19 else None


def owner_token(pid: int | None = None) -> str:
    pid = os.getpid() if pid is None else pid
    return f"{pid}:{process_start_time(pid) or '?'}"


def owner_alive(token: str) -> bool:
    """Whether the process of an ``lbd.owner`` token still lives (a zombie, killed and waiting
    for its parent to collect it, does not: it will never clean up)."""
    pid_text, _, start = token.partition(":")
    if not pid_text.isdigit():
        return False
    return process_start_time(int(pid_text)) == start and not _is_zombie(int(pid_text))


def _is_zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            raw = fh.read()
    except OSError:
        return True
    return raw[raw.rfind(b")") + 2 : raw.rfind(b")") + 3] in (b"Z", b"X")


_CONTAINER_ID = re.compile(r"/containers/([0-9a-f]{64})/")


def own_container_id(mountinfo: str | None = None) -> str | None:
    """The id of the Docker container this process runs in, or None on a plain host.

    Docker bind-mounts the container's own ``hostname``/``hosts``/``resolv.conf`` from
    ``.../containers/<id>/``, which shows in ``/proc/self/mountinfo``.
    """
    if mountinfo is None:
        try:
            with open("/proc/self/mountinfo", encoding="utf-8", errors="replace") as fh:
                mountinfo = fh.read()
        except OSError:
            return None
    match = _CONTAINER_ID.search(mountinfo)
    return match.group(1) if match else None


def container_incarnation(client: Any, container_id: str) -> str | None:
    """``<id>@<StartedAt>`` of a running container, or None if it is missing or not running.

    Raises when the engine cannot tell (a transient API error must not look like a dead owner).
    """
    import docker.errors

    try:
        container = client.containers.get(container_id)
    except docker.errors.NotFound:
        return None
    state = container.attrs.get("State", {})
    if not state.get("Running"):
        return None
    return f"{container.id}@{state.get('StartedAt', '')}"


def owner_container_label(client: Any) -> dict[str, str]:
    """The ``lbd.owner-container`` label when this worker runs in a container of ``client``'s engine."""
    cid = own_container_id()
    try:
        incarnation = container_incarnation(client, cid) if cid else None
    except Exception:
        incarnation = None  # cannot see ourselves on this engine: host and pid labels still apply
    return {LABEL_OWNER_CONTAINER: incarnation} if incarnation else {}


def container_labels(
    spec: LaunchSpec, owner_container: dict[str, str] | None = None
) -> dict[str, str]:
    return {
        LABEL_SANDBOX: "1",
        LABEL_RUN: spec.run_id,
        LABEL_JOB: str(spec.job),
        LABEL_HOST: socket.gethostname(),
        LABEL_OWNER: owner_token(),
        LABEL_DEADLINE: f"{spec.deadline:.0f}",
        **(owner_container or {}),
    }
