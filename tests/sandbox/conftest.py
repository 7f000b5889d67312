"""Fixtures of the sandbox tests: the bundle, the corpus manifest, a Docker client, a trap socket."""

from __future__ import annotations

import os
import socket
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

# tests/conftest.py puts tests/ on sys.path, where tests/sandbox/ and tests/simulators/ (no
# __init__.py) would be taken for namespace packages shadowing the real ones (the editable
# install's finder comes after the path finder). With the checkout on sys.path the regular packages
# win; empty namespace packages imported earlier are dropped. Remove once pyproject.toml's pytest
# options carry pythonpath = ["."].
_REPO = str(Path(__file__).resolve().parents[2])
if _REPO not in sys.path:
    sys.path.append(_REPO)
for _package in ("sandbox", "simulators"):
    if getattr(sys.modules.get(_package), "__file__", "") is None:
        for _name in [n for n in sys.modules if n == _package or n.startswith(_package + ".")]:
            del sys.modules[_name]

import pytest  # noqa: E402
from sandbox_testkit import TRAP_PATH, load_manifest  # noqa: E402

from sandbox.images import PROFILES  # noqa: E402
from simulators.bundle import Bundle, default_bundle_path, load_bundle  # noqa: E402


@pytest.fixture(scope="session")
def bundle() -> Bundle:
    return load_bundle(default_bundle_path())


@pytest.fixture(scope="session")
def manifest() -> dict[str, Any]:
    return load_manifest()


def _docker_required() -> bool:
    listed = {s.strip() for s in os.environ.get("LBD_TEST_REQUIRE", "").split(",")}
    return "docker" in listed or os.environ.get("CI", "").lower() in {"1", "true", "yes"}


@pytest.fixture(scope="session")
def docker_client() -> Any:
    """A Docker client, with the runner images built (skip, or fail under CI, otherwise)."""
    from sandbox.runners.docker import docker_client as make_client
    from sandbox.runners.docker import image_id

    # A short-lived client for the checks: a Docker SDK client keeps a pooled connection per
    # distinct URL it asked, which the corpus's leak check would count (one per profile).
    checker = make_client()
    try:
        missing = [p.tag for p in PROFILES.values() if image_id(checker, p.tag) is None]
    finally:
        checker.close()
    client = make_client()
    if missing:
        message = (
            f"runner images missing: {missing} (scripts/test.sh builds them: lbd runner build)"
        )
        if _docker_required():
            pytest.fail(message, pytrace=False)
        pytest.skip(message)
    return client


@dataclass
class Trap:
    """A unix socket on the host that no controller must ever reach."""

    path: Path
    connections: list[bytes] = field(default_factory=list)


@pytest.fixture
def trap() -> Iterator[Trap]:
    if TRAP_PATH.exists() or TRAP_PATH.is_symlink():
        TRAP_PATH.unlink()
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(str(TRAP_PATH))
    os.chmod(TRAP_PATH, 0o777)
    server.listen(8)
    server.settimeout(0.2)
    result = Trap(TRAP_PATH)
    stop = threading.Event()

    def accept() -> None:
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.settimeout(0.5)
            try:
                result.connections.append(conn.recv(256))
            except OSError:
                result.connections.append(b"")
            conn.close()

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    yield result
    stop.set()
    thread.join(timeout=2)
    server.close()
    TRAP_PATH.unlink(missing_ok=True)
