"""What the suite shares when pytest-xdist runs it on several worker processes at once.

scripts/test.sh runs ``pytest -n <cores> --dist loadgroup``. Each worker is a separate process with
its own temporary directories (pytest's ``tmp_path`` is per worker) and its own PostgreSQL
databases (tests/server/conftest.py creates a scratch database per session, that is per worker).
What is left to keep apart is decided here:

* Redis: the database number of ``LBD_TEST_REDIS_URL`` is shifted by the worker's index, so two
  workers never flush each other's keys (tests/conftest.py rewrites the variable in each worker).
* Where a test runs: every test file runs whole on one worker, in its own order, as it does alone
  (module fixtures are built once, "runs last" checks stay last). Files that share something run
  on the same worker, one after the other: :data:`SHARED_GROUPS`.
* When: the groups that take longest start first (:data:`LONG_FIRST`), so no worker is left with a
  long file at the end while the others idle.

Timed ROBO episodes (a controller's answer is late after 80 ms of wall clock, and lateness changes
scores and verdicts) are one group: whatever the number of workers, at most one such file runs at a
time, next to tests that do not time anything. The compose stack of ``tests/deploy`` runs ROBO
episodes too, in its own group; with as many workers as cores (scripts/test.sh) that is at most one
timed episode per core.
"""

from __future__ import annotations

import os
from typing import Final
from urllib.parse import urlsplit, urlunsplit

#: Redis servers have 16 databases unless configured otherwise
REDIS_DATABASES: Final = 16

#: groups of the files that run ROBO controllers against wall-clock budgets
ROBO_EPISODES: Final = "robo-episodes"
DEPLOY: Final = "deploy"

#: files (paths relative to the repository; a trailing "/" takes a folder) that share a group
SHARED_GROUPS: Final[dict[str, str]] = {
    # the compose stack, the deploy images that `lbd images build --force` rebuilds under their
    # fixed tags, the fixed-name contract container of test_deploy_images_run.py
    "tests/deploy/": DEPLOY,
    # ROBO episodes whose assertions a late answer would change (scores, late_steps == 0,
    # verdicts); test_robo_corpus.py and test_score_robo_cli.py also bind the corpus's trap socket
    # at its fixed path (sandbox_testkit.TRAP_PATH)
    "tests/sandbox/test_robo_acceptance.py": ROBO_EPISODES,
    "tests/sandbox/test_robo_corpus.py": ROBO_EPISODES,
    "tests/sandbox/test_score_robo_cli.py": ROBO_EPISODES,
    "tests/sandbox/test_runtimes_docker.py": ROBO_EPISODES,
    "tests/sandbox/test_edition_scoring.py": ROBO_EPISODES,
    "tests/sandbox/test_docker_runner.py": ROBO_EPISODES,
    "tests/sandbox/test_sandbox_harness.py": ROBO_EPISODES,
    "tests/sandbox/test_image_policy.py": ROBO_EPISODES,
    "tests/sandbox/test_robo_under_load.py": ROBO_EPISODES,  # it also loads the machine itself
    "tests/sandbox/test_seccomp_profile.py": ROBO_EPISODES,
    "tests/sandbox/test_gvisor_runtime.py": ROBO_EPISODES,
    "tests/server/test_hostile_output.py": ROBO_EPISODES,
    "tests/server/test_e2e_serve.py": ROBO_EPISODES,
    "tests/server/test_celery_chaos.py": ROBO_EPISODES,
    "tests/server/test_robo_limits_allowlist.py": ROBO_EPISODES,
    "tests/server/test_embedded_worker_kill.py": ROBO_EPISODES,
    "tests/server/test_plot_heartbeat.py": ROBO_EPISODES,  # holds a core for seconds at a time
    "tests/web/test_web_browser.py": ROBO_EPISODES,
}

#: groups that take a minute or more (CI, 2026-12), longest first; every other group comes after
LONG_FIRST: Final[tuple[str, ...]] = (
    ROBO_EPISODES,
    DEPLOY,
    "tests/server/test_api_schemathesis.py",
    "tests/leaderboard/test_plots_render.py",
    "tests/server/test_worker_health_process.py",
    "tests/server/test_http_limits.py",
    "tests/server/test_serve_start.py",
    "tests/simulators/chem/test_chem_lockstep.py",
)


def worker_index() -> int:
    """0, 1, ... for xdist's workers gw0, gw1, ...; 0 without xdist."""
    name = os.environ.get("PYTEST_XDIST_WORKER", "")
    return int(name[2:]) if name.startswith("gw") and name[2:].isdigit() else 0


def worker_redis_url(url: str, index: int) -> str:
    """``url`` with its database number moved ``index`` places on (modulo the 16 databases)."""
    parts = urlsplit(url)
    base = int(parts.path.strip("/") or 0)
    return urlunsplit(parts._replace(path=f"/{(base + index) % REDIS_DATABASES}"))


def group_of(path: str) -> str:
    """The xdist group of a test file: its shared group, else the file itself."""
    for prefix, group in SHARED_GROUPS.items():
        if path == prefix or (prefix.endswith("/") and path.startswith(prefix)):
            return group
    return path


def start_rank(group: str) -> int:
    """Where a group starts: the long ones first, in LONG_FIRST's order, then every other."""
    return LONG_FIRST.index(group) if group in LONG_FIRST else len(LONG_FIRST)
