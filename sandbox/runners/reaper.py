"""Removes controller containers (and their tmpfs working directories) that nobody owns any more.

If a worker dies, its containers keep running: Docker does not know they belonged to it. A
container is an orphan when its owner process (label ``lbd.owner``) on this host is gone, when the
worker container that owned it (``lbd.owner-container``, any host sharing the engine) is gone,
stopped or restarted, or when its ``lbd.deadline`` has passed, whoever owns it. The reaper runs when a Docker runner starts, when
it closes and every ``interval`` seconds in between; :func:`remove_run` removes one evaluation's
containers outright (its owner does that when the evaluation ends, however it ends).
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sandbox.runners.labels import (
    LABEL_DEADLINE,
    LABEL_HOST,
    LABEL_OWNER,
    LABEL_OWNER_CONTAINER,
    LABEL_RUN,
    LABEL_SANDBOX,
    SANDBOX_FILTER,
    container_incarnation,
    owner_alive,
)
from sandbox.runners.workdir import remove_stale_workdirs

__all__ = ["Reaper", "is_orphan", "remove_run"]

log = logging.getLogger(__name__)


def is_orphan(
    labels: dict[str, str],
    *,
    now: float,
    host: str,
    incarnation: Callable[[str], str | None] | None = None,
) -> bool:
    """Whether a controller container may be removed; ``incarnation`` looks up a worker container."""
    try:
        if float(labels.get(LABEL_DEADLINE, "inf")) < now:
            return True
    except ValueError:
        return True
    owner_container = labels.get(LABEL_OWNER_CONTAINER)
    if owner_container and incarnation is not None:
        container_id = owner_container.partition("@")[0]
        if incarnation(container_id) != owner_container:
            return True  # the worker container is gone, stopped or restarted
    if labels.get(LABEL_HOST) != host:
        return False  # another machine's worker: only its deadline can tell
    return not owner_alive(labels.get(LABEL_OWNER, ""))


def sandbox_containers(client: Any, run_id: str | None = None) -> list[Any]:
    filters: dict[str, Any] = dict(SANDBOX_FILTER)
    if run_id is not None:
        filters = {"label": [f"{LABEL_SANDBOX}=1", f"{LABEL_RUN}={run_id}"]}
    return list(client.containers.list(all=True, filters=filters))


def remove_run(client: Any, run_id: str) -> int:
    """Force-remove every container of evaluation ``run_id``; returns how many."""
    count = 0
    for container in sandbox_containers(client, run_id):
        try:
            container.remove(force=True)
            count += 1
        except Exception as exc:
            log.warning("could not remove %s: %s", container.id[:12], exc)
    return count


class Reaper:
    def __init__(self, client: Any, tmpfs_root: Path) -> None:
        self.client = client
        self.tmpfs_root = tmpfs_root
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def reap_orphans(self) -> int:
        """Remove orphaned containers and stale working directories; returns containers removed."""
        removed = 0
        host = socket.gethostname()
        now = time.time()
        try:
            containers = sandbox_containers(self.client)
        except Exception as exc:
            log.warning("reaper: cannot list containers: %s", exc)
            return 0
        owners: dict[str, str | None] = {}

        def incarnation(container_id: str) -> str | None:
            if container_id not in owners:
                owners[container_id] = container_incarnation(self.client, container_id)
            return owners[container_id]

        for container in containers:
            try:
                orphan = is_orphan(
                    dict(container.labels), now=now, host=host, incarnation=incarnation
                )
            except Exception as exc:  # the engine could not tell: keep it, judge it next time
                log.warning("reaper: cannot judge %s: %s", container.id[:12], exc)
                continue
            if orphan:
                try:
                    container.remove(force=True)
                    removed += 1
                    log.warning(
                        "reaper: removed orphaned controller container %s", container.id[:12]
                    )
                except Exception as exc:
                    log.warning("reaper: could not remove %s: %s", container.id[:12], exc)
        try:
            remove_stale_workdirs(self.tmpfs_root)
        except OSError as exc:
            log.warning("reaper: cannot clean %s: %s", self.tmpfs_root, exc)
        return removed

    def start_timer(self, interval_s: float) -> None:
        if self._thread is not None or interval_s <= 0:
            return

        def loop() -> None:
            while not self._stop.wait(interval_s):
                self.reap_orphans()

        self._thread = threading.Thread(target=loop, name="lbd-reaper", daemon=True)
        self._thread.start()

    def stop_timer(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
