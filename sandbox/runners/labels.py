"""Labels on every controller container, so that a reaper can find and judge orphans.

``lbd.sandbox=1`` marks ours; ``lbd.run`` groups one evaluation's containers; ``lbd.host`` and
``lbd.owner`` (``pid:start-time`` of the process that started it, robust to pid reuse) tell whether
the owner still lives; ``lbd.deadline`` (epoch seconds) is when anyone may remove it regardless.
"""

from __future__ import annotations

import os
import socket
from typing import Final

from sandbox.runners.base import LaunchSpec

LABEL_SANDBOX: Final = "lbd.sandbox"
LABEL_RUN: Final = "lbd.run"
LABEL_JOB: Final = "lbd.job"
LABEL_HOST: Final = "lbd.host"
LABEL_OWNER: Final = "lbd.owner"
LABEL_DEADLINE: Final = "lbd.deadline"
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
    pid_text, _, start = token.partition(":")
    if not pid_text.isdigit():
        return False
    return process_start_time(int(pid_text)) == start


def container_labels(spec: LaunchSpec) -> dict[str, str]:
    return {
        LABEL_SANDBOX: "1",
        LABEL_RUN: spec.run_id,
        LABEL_JOB: str(spec.job),
        LABEL_HOST: socket.gethostname(),
        LABEL_OWNER: owner_token(),
        LABEL_DEADLINE: f"{spec.deadline:.0f}",
    }
