"""Helpers shared by the deployment tests (a module of its own: conftest is not importable)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
COMPOSE_FILE = REPO / "docker-compose.yml"


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in {"1", "true", "yes"}


def compose_cli() -> list[str] | None:
    """``docker compose`` (v2 plugin) if it answers, else None."""
    docker = shutil.which("docker")
    if docker is None:
        return None
    proc = subprocess.run(
        [docker, "compose", "version"], capture_output=True, text=True, check=False
    )
    return [docker, "compose"] if proc.returncode == 0 else None


def lbd(*args: str, timeout: float = 900) -> subprocess.CompletedProcess[str]:
    """Run the ``lbd`` CLI of this checkout in a subprocess."""
    return subprocess.run(
        [sys.executable, "-m", "server.cli.main", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
