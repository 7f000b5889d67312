"""The offline images, built for real, keep their contracts (marker ``docker``).

Building all three takes about two minutes the first time and seconds afterwards (the content
hash matches); these checks then start throwaway containers without any network.
"""

from __future__ import annotations

import json
import os
import subprocess

import pytest
from deploy_support import lbd

pytestmark = pytest.mark.docker


def _run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["docker", "run", "--rm", "--network", "none", "--read-only", "--tmpfs", "/tmp", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def test_a_build_is_rerun_only_when_its_inputs_changed(
    deploy_images: dict[str, dict[str, object]],
) -> None:
    source = os.environ.get("LBD_TEST_IMAGE_SOURCE")
    proc = lbd("images", "build", "--json", *(["--source", source] if source else []))
    assert proc.returncode == 0, proc.stderr
    again = {s["name"]: s for s in map(json.loads, proc.stdout.splitlines())}
    assert set(again) == set(deploy_images) == {"app", "postgres", "redis"}
    for name, state in again.items():
        changed = state["recipe_hash"] != deploy_images[name]["recipe_hash"]
        # (in a shared working tree others' edits can change the app's sources in between)
        assert state["built"] is changed, name
        assert str(state["image_id"]).startswith("sha256:")
        inspect = subprocess.run(
            ["docker", "image", "inspect", "--format",
             "{{index .Config.Labels \"org.lbd-eval.recipe-hash\"}}", str(state["latest"])],
            capture_output=True, text=True, check=True,
        ).stdout.strip()  # fmt: skip
        assert inspect == state["recipe_hash"]


def test_app_image_runs_lbd_as_an_unprivileged_user(
    deploy_images: dict[str, dict[str, object]],
) -> None:
    proc = _run(
        "--entrypoint",
        "python3",
        "lbd-eval/app:latest",
        "-c",
        "import os, server.cli.main; print(os.getuid(), os.getgid())",
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["10001", "10001"]
    proc = _run("lbd-eval/app:latest", "bundle", "verify")
    assert proc.returncode == 0, proc.stderr
    assert "lbd2021: ok" in proc.stdout


@pytest.mark.parametrize(
    ("image", "variable"),
    [
        ("lbd-eval/postgres:latest", "POSTGRES_PASSWORD"),
        ("lbd-eval/redis:latest", "REDIS_PASSWORD"),
    ],
)
def test_database_images_refuse_to_start_without_a_password(
    deploy_images: dict[str, dict[str, object]], image: str, variable: str
) -> None:
    proc = _run(image)
    assert proc.returncode == 1
    assert f"{variable} is not set" in proc.stderr
    proc = _run("-e", f"{variable}=has space", image)
    assert proc.returncode == 1
    assert "may contain only" in proc.stderr


def test_postgres_initialises_with_password_auth_and_answers_health(
    deploy_images: dict[str, dict[str, object]],
) -> None:
    name = "lbd-test-pg-contract"
    subprocess.run(["docker", "rm", "-f", name], capture_output=True, check=False)
    started = subprocess.run(
        ["docker", "run", "-d", "--name", name, "--network", "none", "--read-only",
         "--tmpfs", "/tmp", "--tmpfs", "/run/postgresql:uid=999,gid=999",
         "-e", "POSTGRES_PASSWORD=s3cret", "lbd-eval/postgres:latest"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert started.returncode == 0, started.stderr
    try:
        for _ in range(60):
            health = subprocess.run(
                ["docker", "exec", name, "lbd-healthcheck"], capture_output=True, check=False
            )
            if health.returncode == 0:
                break
            subprocess.run(["sleep", "0.5"], check=True)
        assert health.returncode == 0
        hba = subprocess.run(
            ["docker", "exec", name, "cat", "/var/lib/postgresql/data/pg_hba.conf"],
            capture_output=True, text=True, check=True,
        ).stdout  # fmt: skip
        host_rules = [line.split() for line in hba.splitlines() if line.startswith("host")]
        assert host_rules
        assert all(rule[-1] == "scram-sha-256" for rule in host_rules)
        dbs = subprocess.run(
            ["docker", "exec", name, "psql", "-U", "lbd", "-d", "lbd", "-Atc",
             "select current_user, current_database(), current_setting('jit')"],
            capture_output=True, text=True, check=True,
        ).stdout  # fmt: skip
        assert dbs.strip() == "lbd|lbd|off"
    finally:
        subprocess.run(["docker", "rm", "-f", "-v", name], capture_output=True, check=False)
