"""The server's ROBO settings reach the sandbox: a worker runs controllers under the configured
limits (recorded in every result's provenance; under Docker the container really has them) and
resolves ``metadata`` image names with the configured allowlist, which the upload check uses
too, so an image name is accepted at upload exactly when the worker will run it.

The evaluations here end at the first step (a crash, a memory hog) except one, the scored run of
an allowlisted image, which is the whole validation phase on the local runner (slow)."""

from __future__ import annotations

import io
import json
import os
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from conftest import accepted, make_settings, run_queue, submission, upload
from fastapi.testclient import TestClient
from tests_server_helpers import PROBLEM, auth

from server.app import create_app
from server.db.engine import Database
from server.db.models import Submission
from server.queue.capabilities import Capabilities
from server.settings import Settings

CORPUS = Path(__file__).resolve().parents[1] / "corpus" / "robo"
LOCAL = Capabilities("local", "tests: trusted controllers")
ZERO = b"""class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return [0.0] * self.p
"""
CRASH = b"""class controller:
    def __init__(self, system, d_control):
        pass

    def get_input(self, state, position, target):
        raise RuntimeError("stops at the first step")
"""
#: printed by a controller before it hogs memory: the limits its cgroup really has (v1 or v2)
PROBE = b"""import pathlib

def _first(*paths):
    for path in paths:
        try:
            return pathlib.Path(path).read_text().strip()
        except OSError:
            pass
    return "unreadable"

print("CGROUP-MEMORY", _first("/sys/fs/cgroup/memory.max",
      "/sys/fs/cgroup/memory/memory.limit_in_bytes"), flush=True)
print("CGROUP-PIDS", _first("/sys/fs/cgroup/pids.max", "/sys/fs/cgroup/pids/pids.max"), flush=True)
"""
ROBO_LIMITS = {
    "robo_memory_bytes": 512 << 20,  # lowered from 1 GiB
    "robo_pids": 96,
    "robo_cpus": 8.0,  # above the server cap of 2: lowered to it
    "robo_tmp_bytes": 8 << 20,
    "robo_shm_bytes": 4 << 20,
}


def _zip(files: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, data in files.items():
            archive.writestr(name, data)
    return buffer.getvalue()


ACME = _zip({"controller.py": ZERO, "metadata": b"acme/robo:1\n"})


@pytest.fixture
def allowlist_file(tmp_path: Path) -> Path:
    path = tmp_path / "allowlist.json"
    path.write_text(json.dumps({"images": {"acme/robo:1": "current", "acme/old:*": "2021"}}))
    return path


@pytest.fixture
def settings(database_url: str, tmp_path: Path, allowlist_file: Path) -> Settings:
    """This module's deployment: lowered ROBO limits and an organizer allowlist file."""
    return make_settings(
        database_url, tmp_path / "data", runner_allowlist=allowlist_file, **ROBO_LIMITS
    )


@pytest.fixture
def default_settings(database_url: str, tmp_path: Path) -> Settings:
    """The same database under the built-in allowlist and limits."""
    return make_settings(database_url, tmp_path / "data")


@pytest.fixture
def default_client(
    default_settings: Settings, db: Database, competition: dict[tuple[str, str], int]
) -> Iterator[TestClient]:
    with TestClient(create_app(default_settings, database=db)) as test_client:
        yield test_client


def _evaluate(db: Database, settings: Settings, capabilities: Capabilities) -> None:
    worker_id = f"{capabilities.robo_runner}-worker"
    results = run_queue(db, settings, worker_id=worker_id, capabilities=capabilities)
    assert [str(r) for r in results] == ["recorded"]


def test_the_worker_runs_controllers_under_the_configured_limits(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
) -> None:
    token = make_user("lim", "Limited")
    created = accepted(client, token, competition[("robo", "validation")], CRASH, "controller.py")
    _evaluate(db, settings, LOCAL)
    got = submission(client, token, created["id"])
    assert got["verdict"] == "runtime_error", got["message"]
    limits = got["provenance"]["limits"]
    assert limits == settings.robo_limits().as_dict()
    assert limits["memory_bytes"] == 512 << 20
    assert limits["pids"] == 96
    assert limits["cpus"] == 2.0  # asked for 8: the sandbox's server cap
    assert (limits["tmp_bytes"], limits["shm_bytes"]) == (8 << 20, 4 << 20)


def _require_runner_image() -> None:
    from sandbox.images import PROFILES
    from sandbox.runners.docker import docker_client, image_id

    client = docker_client()
    try:
        present = image_id(client, PROFILES["current"].tag) is not None
    finally:
        client.close()
    if not present:
        message = "the runner image lbd-runner:current is missing (lbd runner build)"
        if os.environ.get("CI", "").lower() in {"1", "true", "yes"}:
            pytest.fail(message, pytrace=False)
        pytest.skip(message)


@pytest.mark.docker
def test_a_memory_hog_under_a_lowered_limit_ends_memory_limit_in_docker(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
) -> None:
    _require_runner_image()
    low = 128 << 20
    hog = PROBE + (CORPUS / "memory_hog" / "controller.py").read_bytes()
    token = make_user("hog", "Hogs")
    created = accepted(client, token, competition[("robo", "validation")], hog, "controller.py")
    docker = Capabilities("docker", None)
    _evaluate(db, settings.model_copy(update={"robo_memory_bytes": low}), docker)
    got = submission(client, token, created["id"])
    assert got["verdict"] == "memory_limit", got["message"]
    assert (got["location"]["trajectory"] is not None, got["location"]["step"]) == (True, 0)
    assert got["provenance"]["runner"]["isolated"] is True
    assert got["provenance"]["limits"]["memory_bytes"] == low
    # the container's own cgroup has the configured limits, not the defaults
    assert f"CGROUP-MEMORY {low}\n" in got["log_tail"], got["log_tail"]
    assert f"CGROUP-PIDS {ROBO_LIMITS['robo_pids']}\n" in got["log_tail"], got["log_tail"]


@pytest.mark.parametrize(("image", "profile"), [("acme/robo:1", "current"), ("acme/old:7", "2021")])
def test_the_allowlist_decides_the_profile_recorded_at_upload(
    client: TestClient,
    db: Database,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    image: str,
    profile: str,
) -> None:
    token = make_user("acme", "Acme")
    data = _zip({"controller.py": ZERO, "metadata": f"{image}\n".encode()})
    created = accepted(client, token, competition[("robo", "validation")], data, "robo.zip")
    with db.read() as session:
        info = session.get(Submission, created["id"]).upload_info  # type: ignore[union-attr]
    assert (info["image_name"], info["profile"]) == (image, profile)


def test_without_the_allowlist_an_unknown_name_runs_on_the_2021_profile_with_a_warning(
    default_client: TestClient,
    db: Database,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
) -> None:
    """The 2021 competition's policy (bundles/lbd2021/robo/images.json): 2021 accepted any image."""
    token = make_user("acme", "Acme")
    created = accepted(default_client, token, competition[("robo", "validation")], ACME, "robo.zip")
    with db.read() as session:
        info = session.get(Submission, created["id"]).upload_info  # type: ignore[union-attr]
    assert (info["image_name"], info["profile"]) == ("acme/robo:1", "2021")
    warning = "image acme/robo:1 is not available here; ran on lbd-runner:2021"
    assert any(w["message"] == warning for w in info["warnings"]), info["warnings"]
    assert any(w["message"] == warning for w in created["upload_warnings"]), created


@pytest.fixture
def refusing_file(tmp_path: Path) -> Path:
    """An organizer who accepts no image the lists do not name."""
    path = tmp_path / "refusing.json"
    path.write_text(json.dumps({"images": {}, "unknown_images": {"action": "refuse"}}))
    return path


def test_an_organizer_who_refuses_unknown_names_gets_the_upload_refused_naming_them(
    database_url: str,
    tmp_path: Path,
    refusing_file: Path,
    db: Database,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
) -> None:
    settings = make_settings(database_url, tmp_path / "data", runner_allowlist=refusing_file)
    token = make_user("acme", "Acme")
    phase = competition[("robo", "validation")]
    with TestClient(create_app(settings, database=db)) as refusing:
        refused = upload(refusing, token, phase, ACME, "robo.zip")
        assert (refused.status_code, refused.headers["content-type"]) == (422, PROBLEM)
        problem = refused.json()
        assert (problem["code"], problem["location"]["file"]) == ("unknown_image", "metadata")
        assert "'acme/robo:1'" in problem["detail"]
        assert (
            "docker.io/learningbydoingdocker/codalab-competition-docker:latest"
            in (problem["detail"])
        )
        assert (
            "docker.io/learningbydoingdocker/lbd2021-r-example:latest"
            in (problem["details"]["accepted"])
        )
        used = refusing.get(f"/api/v1/phases/{phase}", headers=auth(token)).json()
    assert used["quota_used"] == 0


def test_a_worker_whose_allowlist_refuses_finds_the_upload_invalid_naming_the_image(
    client: TestClient,
    db: Database,
    settings: Settings,
    refusing_file: Path,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
) -> None:
    """A deployment whose API and worker disagree: the worker's own list decides, and says so."""
    token = make_user("acme", "Acme")
    created = accepted(client, token, competition[("robo", "validation")], ACME, "robo.zip")
    _evaluate(db, settings.model_copy(update={"runner_allowlist": refusing_file}), LOCAL)
    got = submission(client, token, created["id"])
    assert got["verdict"] == "invalid_submission"
    assert got["message"].startswith("unknown_image: ")
    assert "'acme/robo:1'" in got["message"]
    assert got["location"]["file"] == "metadata"


@pytest.mark.slow
@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)  # the database adds nothing
def test_an_allowlisted_image_name_is_accepted_and_scored(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
) -> None:
    token = make_user("acme", "Acme")
    created = accepted(client, token, competition[("robo", "validation")], ACME, "robo.zip")
    _evaluate(db, settings, LOCAL)
    got = submission(client, token, created["id"])
    assert got["verdict"] == "scored", got["message"]
    assert got["score"] is not None
    uploaded = got["provenance"]["submission"]
    assert (uploaded["image_name"], uploaded["profile"]) == ("acme/robo:1", "current")
    assert got["provenance"]["n_trajectories"] == 240
