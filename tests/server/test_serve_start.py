"""``lbd serve`` without a Docker engine (a subprocess whose DOCKER_HOST answers nothing): it says
at start that ROBO controllers will not run, tells every ROBO uploader so, and leaves the upload
queued -- never running it unisolated; only ``--allow-local-runner`` changes that, loudly. The
first start prints the organizer's token; a restart on the same data does not print one again."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from service_stack import LBD, free_port, wait_for
from tests_server_helpers import auth

pytestmark = pytest.mark.slow
CONTROLLER = b"""class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return [0.0] * self.p
"""


def _env(data: Path, **extra: str) -> dict[str, str]:
    return {
        **{k: v for k, v in os.environ.items() if k != "LBD_DATABASE_URL"},
        "LBD_DATA_DIR": str(data),
        "DOCKER_HOST": f"unix://{data}/no-docker.sock",  # nothing listens there
        "LBD_HEARTBEAT_SECONDS": "0.5",
        "LBD_POLL_SECONDS": "0.2",
        **extra,
    }


def _start(env: dict[str, str], log: Path, *args: str) -> tuple[subprocess.Popen[str], str]:
    port = free_port()
    with log.open("w") as err:
        process = subprocess.Popen(
            [str(LBD), "serve", "--port", str(port), *args],
            env=env, stdout=subprocess.PIPE, stderr=err, text=True,
        )  # fmt: skip
    url = f"http://127.0.0.1:{port}"

    def up() -> bool:
        assert process.poll() is None, log.read_text()
        try:
            return httpx.get(f"{url}/healthz", timeout=2).status_code == 200
        except httpx.HTTPError:
            return False

    wait_for(up, 90, "lbd serve to answer")
    return process, url


def _stop(process: subprocess.Popen[str]) -> str:
    process.send_signal(signal.SIGTERM)
    try:
        out, _ = process.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        process.kill()
        out, _ = process.communicate(timeout=10)
    return out


def test_without_docker_robo_never_runs_unisolated_unless_allowed(tmp_path: Path) -> None:
    data = tmp_path / "data"
    env = _env(data, LBD_WORKERS="1")
    first_log = tmp_path / "first.log"
    process, url = _start(env, first_log)
    try:
        assert process.stdout is not None
        line = process.stdout.readline()
        assert "shown only this once" in line, line + first_log.read_text()
        organizer = line.rsplit(" ", 1)[-1].strip()
        said = first_log.read_text()
        assert "WARNING: no Docker engine answers" in said, said
        assert "ROBO submissions wait in the queue" in said
        participant = subprocess.run(
            [str(LBD), "admin", "create-user", "rob", "--team", "Robots"],
            env=env, capture_output=True, text=True, check=True, timeout=60,
        ).stdout.strip()  # fmt: skip
        with httpx.Client(base_url=url, timeout=60) as http:

            def worker_up() -> Any:
                workers = http.get("/api/v1/admin/workers", headers=auth(organizer)).json()
                return [w for w in workers if w["alive"]]

            [worker] = wait_for(worker_up, 60, "the embedded worker to register")
            assert worker["capabilities"]["tracks"] == ["chem"]
            assert worker["pid"] != process.pid  # a worker process, not the API's
            queue = http.get("/api/v1/admin/queue", headers=auth(organizer)).json()
            assert queue["robo_isolation"].startswith("none")
            phase = http.get("/api/v1/competitions/lbd2021/tracks/robo/phases/validation").json()
            created = http.post(
                f"/api/v1/phases/{phase['id']}/submissions",
                files={"file": ("controller.py", CONTROLLER)},
                headers=auth(participant),
            )
            assert created.status_code == 201, created.text
            [notice] = created.json()["notices"]
            assert "never runs unisolated" in notice
            assert "no Docker engine answers" in notice
            time.sleep(3)  # the worker polls every 0.2 s: it had every chance to take it
            sub = http.get(f"/api/v1/submissions/{created.json()['id']}", headers=auth(participant))
            assert (sub.json()["state"], sub.json()["progress"]["done"]) == ("queued", 0)
    finally:
        _stop(process)

    second_log = tmp_path / "second.log"
    process, url = _start(_env(data, LBD_WORKERS="0"), second_log, "--allow-local-runner")
    try:
        said = second_log.read_text()
        assert "the organizer allowed the local runner" in said, said
        assert "WITHOUT isolation" in said
        me = httpx.get(f"{url}/api/v1/me", headers=auth(organizer), timeout=30)
        assert me.json()["user"]["role"] == "organizer"  # the same organizer, same token
    finally:
        out = _stop(process)
    assert "shown only this once" not in out
    assert out.strip() == ""  # nothing else on stdout either
