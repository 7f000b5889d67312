"""How scripts/test.sh splits the suite over pytest-xdist workers (tests/support/workers.py)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from support import workers

REPO = Path(__file__).resolve().parent.parent


def test_every_grouped_file_exists() -> None:
    """A renamed file would silently leave its group (and run beside what it must not)."""
    for prefix in workers.SHARED_GROUPS:
        assert (REPO / prefix).exists(), prefix
    for group in workers.LONG_FIRST:
        assert group in workers.SHARED_GROUPS.values() or (REPO / group).is_file(), group


def test_files_share_a_group_only_when_listed() -> None:
    assert workers.group_of("tests/deploy/test_deploy_stack.py") == workers.DEPLOY
    assert workers.group_of("tests/deploy/controllers/probe_network.py") == workers.DEPLOY
    assert workers.group_of("tests/sandbox/test_robo_corpus.py") == workers.ROBO_EPISODES
    assert workers.group_of("tests/server/test_celery_chaos.py") == workers.ROBO_EPISODES
    assert workers.group_of("tests/server/test_api_roles.py") == "tests/server/test_api_roles.py"
    assert workers.group_of("tests/deployment.py") == "tests/deployment.py"  # not a folder match


def test_long_groups_start_first_in_their_order() -> None:
    ranks = [workers.start_rank(g) for g in (*workers.LONG_FIRST, "tests/test_bundle.py")]
    assert ranks == sorted(ranks) == list(range(len(workers.LONG_FIRST) + 1))


@pytest.mark.parametrize(
    ("url", "index", "shifted"),
    [
        ("redis://127.0.0.1:6379/0", 0, "redis://127.0.0.1:6379/0"),
        ("redis://127.0.0.1:6379/7", 1, "redis://127.0.0.1:6379/8"),
        ("redis://:secret@127.0.0.1:6379/15", 2, "redis://:secret@127.0.0.1:6379/1"),
        ("redis://127.0.0.1:6379", 3, "redis://127.0.0.1:6379/3"),
    ],
)
def test_each_worker_has_its_own_redis_database(url: str, index: int, shifted: str) -> None:
    assert workers.worker_redis_url(url, index) == shifted


def test_worker_index_follows_xdist_s_worker_name(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw3")
    assert workers.worker_index() == 3
    monkeypatch.delenv("PYTEST_XDIST_WORKER")
    assert workers.worker_index() == 0


def test_under_xdist_a_file_stays_on_one_worker_and_long_groups_go_first(tmp_path: Path) -> None:
    """The collection each worker reports: every test carries its group, long groups first,
    each file's tests in their own order."""
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
         "tests/test_bundle.py", "tests/sandbox/test_score_robo_cli.py",
         "tests/sandbox/test_robo_acceptance.py", "tests/deploy/test_deploy_compose_file.py"],
        cwd=REPO, env={**_env(), "PYTEST_XDIST_WORKER": "gw1"},
        capture_output=True, text=True, check=False, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    ids = [line for line in out.stdout.splitlines() if "::" in line]
    files = [i.split("::")[0] for i in ids]
    first_of = {f: files.index(f) for f in dict.fromkeys(files)}
    assert list(first_of) == [
        "tests/sandbox/test_score_robo_cli.py",  # collected after test_bundle.py, but grouped
        "tests/sandbox/test_robo_acceptance.py",
        "tests/deploy/test_deploy_compose_file.py",
        "tests/test_bundle.py",
    ]
    assert files == sorted(files, key=list(first_of).index)  # no file is split
    alone = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
         "tests/test_bundle.py"],
        cwd=REPO, env=_env(), capture_output=True, text=True, check=False, timeout=300,
    ).stdout  # fmt: skip
    assert [i for i in ids if i.startswith("tests/test_bundle.py")] == [
        line for line in alone.splitlines() if "::" in line
    ]


def _env() -> dict[str, str]:
    import os

    return {k: v for k, v in os.environ.items() if k != "PYTEST_XDIST_WORKER"}
