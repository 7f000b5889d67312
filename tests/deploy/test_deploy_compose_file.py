"""docker-compose.yml keeps the properties the operations docs promise.

Static checks on the parsed file (no engine needed) and, where the Compose CLI is installed,
what `docker compose config` makes of it: it resolves with the passwords set and refuses to
without them, naming the variable.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path
from typing import Any

import pytest
import yaml
from deploy_support import COMPOSE_FILE, REPO

APP_SERVICES = ("migrate", "api", "worker")


@pytest.fixture(scope="module")
def spec() -> dict[str, Any]:
    loaded = yaml.safe_load(COMPOSE_FILE.read_text())
    assert isinstance(loaded, dict)
    return loaded


def _volumes(service: dict[str, Any]) -> list[str]:
    """Sources of a service's mounts, short or long syntax."""
    out = []
    for volume in service.get("volumes", []):
        out.append(volume.split(":", 1)[0] if isinstance(volume, str) else str(volume["source"]))
    return out


def test_stack_has_the_services_of_the_design(spec: dict[str, Any]) -> None:
    assert set(spec["services"]) == {"postgres", "redis", "migrate", "api", "worker"}


def test_passwords_have_no_defaults() -> None:
    files = [COMPOSE_FILE, *sorted((REPO / "deploy").glob("compose.*.yml"))]
    text = "\n".join(f.read_text() for f in files)
    uses = re.findall(r"\$\{([A-Z_]*PASSWORD[A-Z_]*)([^}]*)\}", text)
    assert {name for name, _ in uses} == {"POSTGRES_PASSWORD", "REDIS_PASSWORD"}
    for name, rest in uses:
        assert rest.startswith(":?"), f"${{{name}{rest}}} must be required (:?), not defaulted"
    example = (REPO / "deploy/env.example").read_text()
    assert re.search(r"^POSTGRES_PASSWORD=$", example, re.M)
    assert re.search(r"^REDIS_PASSWORD=$", example, re.M)


def test_health_gates_the_start_order(spec: dict[str, Any]) -> None:
    services = spec["services"]
    for name in ("postgres", "redis", "api", "worker"):
        assert services[name]["healthcheck"]["test"], f"{name} has no healthcheck"
    # the worker's is the probe of that very worker (tests/server/test_worker_health*.py)
    assert services["worker"]["healthcheck"]["test"] == ["CMD", "lbd", "worker", "--check"]
    assert services["migrate"]["depends_on"] == {"postgres": {"condition": "service_healthy"}}
    assert services["migrate"]["restart"] == "no"
    for name in ("api", "worker"):
        depends = services[name]["depends_on"]
        assert depends["migrate"] == {"condition": "service_completed_successfully"}
        assert depends["postgres"] == {"condition": "service_healthy"}
        assert depends["redis"] == {"condition": "service_healthy"}


def test_migrations_run_once_in_their_own_service(spec: dict[str, Any]) -> None:
    assert spec["services"]["migrate"]["command"] == ["admin", "migrate"]
    assert spec["services"]["api"]["environment"]["LBD_WORKERS"] == "0"


def test_docker_socket_is_mounted_into_the_worker_only(spec: dict[str, Any]) -> None:
    for name, service in spec["services"].items():
        has_socket = any("docker.sock" in source for source in _volumes(service))
        assert has_socket == (name == "worker"), name
        assert not service.get("privileged", False), f"{name} must not be privileged"


def test_worker_is_scalable_and_unreachable_from_outside(spec: dict[str, Any]) -> None:
    worker = spec["services"]["worker"]
    assert "container_name" not in worker
    assert "ports" not in worker
    assert worker["networks"] == ["backend"]
    assert spec["networks"]["backend"]["internal"] is True
    for name in ("postgres", "redis", "migrate"):
        assert spec["services"][name]["networks"] == ["backend"], name
        assert "ports" not in spec["services"][name], name
    assert set(spec["services"]["api"]["networks"]) == {"backend", "frontend"}


def test_worker_shares_host_directories_at_the_same_paths(spec: dict[str, Any]) -> None:
    binds = [v for v in spec["services"]["worker"]["volumes"] if isinstance(v, dict)]
    by_source = {v["source"]: v for v in binds}
    from sandbox.runners.workdir import DEFAULT_TMPFS_ROOT

    sandbox = by_source[str(DEFAULT_TMPFS_ROOT)]  # where the sandbox mounts workdirs
    assert sandbox["target"] == sandbox["source"]
    assert sandbox["bind"]["propagation"] == "rshared"
    from sandbox.cores import DEFAULT_LOCK_DIR

    cores = by_source[str(DEFAULT_LOCK_DIR)]  # every worker of the host: one core allocator
    assert cores["target"] == cores["source"]
    assert cores.get("read_only") is not True
    tmp = by_source["${LBD_WORKER_TMP:-/var/lib/lbd-eval/worker-tmp}"]
    assert tmp["target"] == tmp["source"]
    assert spec["services"]["worker"]["environment"]["TMPDIR"] == tmp["source"]


def test_state_lives_in_named_volumes(spec: dict[str, Any]) -> None:
    assert set(spec["volumes"]) == {"pgdata", "redisdata", "blobs"}
    assert "pgdata" in _volumes(spec["services"]["postgres"])
    assert "redisdata" in _volumes(spec["services"]["redis"])
    for name in APP_SERVICES:
        assert "blobs" in _volumes(spec["services"][name]), name


def test_containers_are_hardened(spec: dict[str, Any]) -> None:
    for name, service in spec["services"].items():
        assert service.get("read_only") is True, name
        assert "ALL" in service.get("cap_drop", []), name
        assert "no-new-privileges:true" in service.get("security_opt", []), name
    assert "SYS_ADMIN" in spec["services"]["worker"]["cap_add"]
    assert "SYS_NICE" in spec["services"]["worker"]["cap_add"]  # the harness's priority
    for name in ("api", "migrate"):
        assert "cap_add" not in spec["services"][name], name


def _config(
    compose: list[str], env: dict[str, str], *files: Path
) -> subprocess.CompletedProcess[str]:
    args = [*compose, "--project-directory", str(REPO)]
    for file in files or (COMPOSE_FILE,):
        args += ["-f", str(file)]
    clean = {k: v for k, v in os.environ.items() if not k.startswith(("LBD_", "POSTGRES", "REDIS"))}
    return subprocess.run(
        [*args, "--env-file", "/dev/null", "config", "--format", "json"],
        capture_output=True,
        text=True,
        env={**clean, **env},
        check=False,
    )


def test_compose_refuses_to_start_without_passwords(compose: list[str]) -> None:
    proc = _config(compose, {"REDIS_PASSWORD": "r"})
    assert proc.returncode != 0
    assert "POSTGRES_PASSWORD" in proc.stderr
    proc = _config(compose, {"POSTGRES_PASSWORD": "p", "REDIS_PASSWORD": ""})
    assert proc.returncode != 0
    assert "REDIS_PASSWORD" in proc.stderr


def test_compose_resolves_the_urls_from_the_passwords(compose: list[str]) -> None:
    proc = _config(compose, {"POSTGRES_PASSWORD": "pg-secret", "REDIS_PASSWORD": "redis-secret"})
    assert proc.returncode == 0, proc.stderr
    services = json.loads(proc.stdout)["services"]
    env = services["worker"]["environment"]
    assert env["LBD_DATABASE_URL"] == "postgresql+psycopg://lbd:pg-secret@postgres:5432/lbd"
    assert env["LBD_REDIS_URL"] == "redis://:redis-secret@redis:6379/0"
    assert services["postgres"]["environment"]["POSTGRES_PASSWORD"] == "pg-secret"
    assert services["api"]["ports"][0]["host_ip"] == "127.0.0.1"


def test_registry_override_builds_every_image(compose: list[str]) -> None:
    proc = _config(
        compose,
        {"POSTGRES_PASSWORD": "p", "REDIS_PASSWORD": "r"},
        COMPOSE_FILE,
        REPO / "deploy/compose.registry.yml",
    )
    assert proc.returncode == 0, proc.stderr
    services = json.loads(proc.stdout)["services"]
    for name, service in services.items():
        dockerfile = Path(service["build"]["context"]) / service["build"]["dockerfile"]
        assert dockerfile.is_file(), f"{name}: {dockerfile}"


def test_organizer_settings_of_the_controllers_reach_api_and_workers(spec: dict[str, Any]) -> None:
    """The ROBO limits are passed on from .env when set (and only then: unset, the settings'
    defaults apply), and every app service reads the allowlist from one read-only mounted file."""
    from server.settings import ROBO_LIMIT_SETTINGS

    for name in APP_SERVICES:
        service = spec["services"][name]
        env = service["environment"]
        for setting in ROBO_LIMIT_SETTINGS:
            variable = f"LBD_{setting.upper()}"
            assert variable in env, f"{name}: {variable}"
            assert env[variable] is None, f"{name}: {variable} must come from .env only"
        mounts = {
            v["target"]: v for v in service["volumes"] if isinstance(v, dict) and "target" in v
        }
        allowlist = mounts[env["LBD_RUNNER_ALLOWLIST"]]
        assert allowlist["read_only"] is True
        assert allowlist["source"] == "${LBD_RUNNER_ALLOWLIST_FILE:-./deploy/runner-allowlist.json}"


def test_the_shipped_allowlist_is_the_built_in_one() -> None:
    """Mounting deploy/runner-allowlist.json changes nothing until an organizer edits it."""
    from sandbox.images import ImageAllowlist

    shipped = ImageAllowlist.from_file(REPO / "deploy/runner-allowlist.json")
    assert shipped == ImageAllowlist.default()


def test_robo_limits_in_dotenv_resolve_into_the_workers(compose: list[str]) -> None:
    proc = _config(
        compose,
        {"POSTGRES_PASSWORD": "p", "REDIS_PASSWORD": "r", "LBD_ROBO_MEMORY_BYTES": "536870912"},
    )
    assert proc.returncode == 0, proc.stderr
    services = json.loads(proc.stdout)["services"]
    assert services["worker"]["environment"]["LBD_ROBO_MEMORY_BYTES"] == "536870912"
    assert services["worker"]["environment"]["LBD_ROBO_PIDS"] is None  # unset stays unset


def test_host_setup_prepares_the_core_locks_and_the_controllers_cgroup_parent() -> None:
    """deploy/host-setup.sh sets what the workers (cgroup tree read-only) cannot: the values of
    sandbox/runners/cgroups.py, and the lock directory of sandbox/cores.py."""
    from sandbox.cores import DEFAULT_LOCK_DIR
    from sandbox.runners import cgroups

    script = (REPO / "deploy" / "host-setup.sh").read_text()
    assert f"CORES_DIR={DEFAULT_LOCK_DIR}\n" in script
    assert f"CGROUP_PARENT={cgroups.PARENT_NAME}\n" in script
    assert (
        f'echo {cgroups.PARENT_CPU_SHARES} > "/sys/fs/cgroup/cpu/$CGROUP_PARENT/cpu.shares"'
        in script
    )
    assert f"echo {cgroups.PARENT_CPU_WEIGHT_V2} > " in script
    assert f'echo {cgroups.PARENT_PIDS} > "/sys/fs/cgroup/pids/$CGROUP_PARENT/pids.max"' in script
    assert cgroups.PARENT_MEMORY_FRACTION == 0.5  # host-setup.sh writes MemTotal / 2
