"""Test-suite wiring: marker-driven service detection.

Tests marked ``docker``, ``postgres``, ``redis`` or ``browser`` need a real service. Where it is not
reachable they are skipped with the reason shown in the summary, except when the service is
required (``CI=true``, or ``LBD_TEST_REQUIRE`` lists it): then they fail, so CI cannot go green by
skipping.

Under pytest-xdist (scripts/test.sh) each worker gets its own Redis database, every test file runs
whole on one worker, and files sharing a fixed host resource share a worker (tests/support/workers.py).
"""

from __future__ import annotations

import functools
import os
import shutil
from pathlib import Path

import pytest
from support import workers

# Before any test module loads numpy: the suite computes with the pinned BLAS kernel, whatever
# OPENBLAS_* the calling shell has (pytest_configure checks that it took).
from simulators import blas

SERVICE_MARKERS = ("docker", "postgres", "redis", "browser")
REPO = Path(__file__).resolve().parent.parent


def required_services() -> set[str]:
    listed = {s.strip() for s in os.environ.get("LBD_TEST_REQUIRE", "").split(",") if s.strip()}
    if os.environ.get("CI", "").lower() in {"1", "true", "yes"}:
        listed |= set(SERVICE_MARKERS)
    return listed


@functools.cache
def service_problem(name: str) -> str | None:
    """Why the service cannot be used here, or None when it is available."""
    if name == "docker":
        try:
            import docker

            client = docker.from_env(timeout=5)
            client.ping()
        except Exception as exc:
            return f"no Docker engine answers ({type(exc).__name__}: {exc})"
        return None
    if name == "postgres":
        url = os.environ.get("LBD_TEST_POSTGRES_URL")
        if not url:
            return "LBD_TEST_POSTGRES_URL is not set (scripts/services.sh sets it)"
        try:
            import sqlalchemy

            engine = sqlalchemy.create_engine(url)
            with engine.connect() as conn:
                conn.execute(sqlalchemy.text("SELECT 1"))
            engine.dispose()
        except Exception as exc:
            return f"PostgreSQL at {url} is not reachable ({type(exc).__name__})"
        return None
    if name == "redis":
        url = os.environ.get("LBD_TEST_REDIS_URL")
        if not url:
            return "LBD_TEST_REDIS_URL is not set (scripts/services.sh sets it)"
        try:
            import redis

            redis.Redis.from_url(url, socket_timeout=2).ping()
        except Exception as exc:
            return f"Redis at {url} is not reachable ({type(exc).__name__})"
        return None
    if name == "browser":
        chromium = os.environ.get("LBD_TEST_CHROMIUM") or shutil.which("chromium")
        if not chromium:
            return "Chromium is not installed (apt-get install chromium)"
        try:
            import playwright.sync_api  # noqa: F401
        except ImportError:
            return "the playwright Python package is not installed"
        return None
    raise ValueError(name)


def pytest_runtest_setup(item: pytest.Item) -> None:
    required = required_services()
    for name in SERVICE_MARKERS:
        if item.get_closest_marker(name) is None:
            continue
        problem = service_problem(name)
        if problem is None:
            continue
        if name in required:
            pytest.fail(f"required service {name} is missing: {problem}", pytrace=False)
        pytest.skip(f"{name}: {problem}")


def pytest_configure(config: pytest.Config) -> None:
    """Every figure the suite checks is computed with the pinned BLAS kernel; an xdist worker
    takes the Redis database of its own."""
    blas.check()
    url = os.environ.get("LBD_TEST_REDIS_URL")
    if url and "PYTEST_XDIST_WORKER" in os.environ:
        os.environ["LBD_TEST_REDIS_URL"] = workers.worker_redis_url(url, workers.worker_index())


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Each test joins its file's xdist group (a shared one for files using one fixed host
    resource); under xdist the long groups are put first, each keeping its tests' order."""
    if not config.pluginmanager.hasplugin("xdist"):
        return
    groups = {}
    for item in items:
        groups[item.nodeid] = group = workers.group_of(item.path.relative_to(REPO).as_posix())
        item.add_marker(pytest.mark.xdist_group(group))
    if "PYTEST_XDIST_WORKER" in os.environ:
        items.sort(key=lambda item: workers.start_rank(groups[item.nodeid]))
