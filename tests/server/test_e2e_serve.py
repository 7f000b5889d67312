"""End to end on a running ``lbd serve`` (a subprocess with its embedded worker): upload the 2021
Ajoo CHEM file and a ROBO controller over HTTP, wait for the scores, find them on the leaderboards
with the figures of ACCEPTANCE.md; then kill -9 the worker in the middle of a ROBO evaluation and
watch the evaluation finish on the restarted worker, recorded exactly once, no container left."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from conftest import AJOO
from service_stack import free_port, wait_for
from tests_server_helpers import auth

pytestmark = pytest.mark.slow
LBD = Path(sys.executable).with_name("lbd")
#: what /api/v1/admin/queue says of ROBO isolation while no worker is alive
NO_WORKER = "none (ROBO submissions wait for a worker with Docker)"
ZERO_CONTROLLER = b"""class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return [0.0] * self.p
"""


@dataclass
class Served:
    url: str
    organizer: str
    env: dict[str, str]
    process: subprocess.Popen[str]
    log: Path

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=60)

    def admin_user(self, name: str, team: str) -> str:
        out = subprocess.run(
            [str(LBD), "admin", "create-user", name, "--team", team, "--json"],
            env=self.env, capture_output=True, text=True, check=True, timeout=60,
        )  # fmt: skip
        token: str = json.loads(out.stdout)["token"]
        return token


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    data = tmp_path_factory.mktemp("serve")
    port = free_port()
    env = {
        **os.environ,
        "LBD_DATA_DIR": str(data),
        "LBD_WORKERS": "1",
        "LBD_ROBO_JOBS": "1",
        "LBD_LEASE_SECONDS": "6",
        "LBD_HEARTBEAT_SECONDS": "1",
        "LBD_JANITOR_SECONDS": "1",
        "LBD_POLL_SECONDS": "0.5",
    }
    env.pop("LBD_DATABASE_URL", None)
    log = data / "serve.log"
    with log.open("w") as err:
        process = subprocess.Popen(
            [str(LBD), "serve", "--port", str(port)],
            env=env, stdout=subprocess.PIPE, stderr=err, text=True,
        )  # fmt: skip
        assert process.stdout is not None
        line = process.stdout.readline()  # the organizer's token, printed once
        assert "shown only this once" in line, line + log.read_text()
        token = line.rsplit(" ", 1)[-1].strip()
        url = f"http://127.0.0.1:{port}"

        def up() -> bool:
            try:
                return httpx.get(f"{url}/healthz", timeout=2).status_code == 200
            except httpx.HTTPError:
                return False

        wait_for(up, 60, "lbd serve to answer")
        try:
            yield Served(url, token, env, process, log)
        finally:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(60)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(10)


def phase_id(http: httpx.Client, track: str, phase: str) -> int:
    found: int = http.get(f"/api/v1/competitions/lbd2021/tracks/{track}/phases/{phase}").json()[
        "id"
    ]
    return found


def submit(http: httpx.Client, token: str, phase: int, name: str, data: bytes) -> dict[str, Any]:
    response = http.post(
        f"/api/v1/phases/{phase}/submissions", files={"file": (name, data)}, headers=auth(token)
    )
    assert response.status_code == 201, response.text
    body: dict[str, Any] = response.json()
    return body


def finished(http: httpx.Client, token: str, sid: int) -> dict[str, Any] | None:
    body: dict[str, Any] = http.get(f"/api/v1/submissions/{sid}", headers=auth(token)).json()
    return body if body["state"] == "done" else None


def test_chem_end_to_end(served: Served) -> None:
    token = served.admin_user("ajoo", "Ajoo")
    ajoo = AJOO.read_bytes()
    with served.client() as http:
        validation, final = phase_id(http, "chem", "validation"), phase_id(http, "chem", "final")
        v = submit(http, token, validation, "submission.csv", ajoo)
        f = submit(http, token, final, "submission.csv", ajoo)
        done = wait_for(lambda: finished(http, token, v["id"]), 120, "the validation evaluation")
        assert done["verdict"] == "scored"
        board = http.get(f"/api/v1/phases/{validation}/leaderboard").json()
        assert board["rows"][0]["team"] == "Ajoo"
        assert board["rows"][0]["score"] == pytest.approx(0.084143, abs=5e-7)  # ACCEPTANCE.md
        hidden = wait_for(lambda: finished(http, token, f["id"]), 120, "the final evaluation")
        assert (hidden["verdict"], hidden["score"], hidden["scores_hidden"]) == (
            "scored",
            None,
            True,
        )
        assert http.get(f"/api/v1/phases/{final}/leaderboard").json()["rows"] == []
        published = http.post(f"/api/v1/phases/{final}/publish", headers=auth(served.organizer))
        assert published.status_code == 200
        row = http.get(f"/api/v1/phases/{final}/leaderboard").json()["rows"][0]
        assert row["team"] == "Ajoo"
        assert abs(row["score"] - 0.08900573360205216) < 1e-9  # ACCEPTANCE.md, tolerance 1e-9
        metrics = http.get("/metrics").text
        assert 'lbd_evaluations_finished{track="chem",verdict="scored"} 2' in metrics


def _zip(files: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return buffer.getvalue()


@pytest.mark.docker
def test_robo_end_to_end_in_docker(served: Served) -> None:
    with served.client() as http:

        def isolation() -> str | None:
            queue = http.get("/api/v1/admin/queue", headers=auth(served.organizer)).json()
            return str(queue["robo_isolation"]) if queue["robo_isolation"] != NO_WORKER else None

        # the embedded worker registers a moment after lbd serve answers (longer on a busy host)
        assert wait_for(isolation, 60, "the embedded worker to register") == "docker"
        token = served.admin_user("zero", "Zero")
        phase = phase_id(http, "robo", "validation")
        sub = submit(http, token, phase, "zero.zip", _zip({"controller.py": ZERO_CONTROLLER}))
        assert sub["notices"] == []  # isolated: nothing to warn about
        done = wait_for(lambda: finished(http, token, sub["id"]), 600, "the ROBO evaluation", 1.0)
        assert done["verdict"] == "scored", done["message"]
        assert done["progress"] == {"done": 240, "total": 240}
        assert done["score"] == pytest.approx(100.0, abs=1e-6)  # ACCEPTANCE.md: zero scores 100
        assert done["provenance"]["runner"]["runner"] == "docker"
        assert done["provenance"]["runner"]["image_digest"].startswith("sha256:")
        assert len(done["systems"]) == 12
        row = http.get(f"/api/v1/phases/{phase}/leaderboard").json()["rows"][0]
        assert row["team"] == "Zero"
        assert set(row["kinds"]) == {"bumblebee", "beetle", "butterfly"}
        assert f"{row['score']:.3f}" == "100.000"
        items = http.get(f"/api/v1/submissions/{sub['id']}/items", headers=auth(token)).json()
        assert len(items) == 240
        path = http.get(
            f"/api/v1/submissions/{sub['id']}/items/{items[0]['item']}/series", headers=auth(token)
        ).json()["arrays"]
        assert (len(path["positions"]), len(path["controls"])) == (201, 200)


@pytest.mark.docker
def test_worker_killed_mid_robo_evaluation_is_finished_by_its_successor(served: Served) -> None:
    import docker

    with served.client() as http:
        token = served.admin_user("phoenix", "Phoenix")
        phase = phase_id(http, "robo", "validation")
        sub = submit(http, token, phase, "controller.py", ZERO_CONTROLLER)
        org = auth(served.organizer)

        def busy_worker() -> dict[str, Any] | None:
            for w in http.get("/api/v1/admin/workers", headers=org).json():
                if w["alive"] and w["current_evaluation_id"] is not None:
                    progress = http.get(
                        f"/api/v1/submissions/{sub['id']}", headers=auth(token)
                    ).json()
                    if progress["progress"]["done"] >= 20:
                        return dict(w)
            return None

        victim = wait_for(busy_worker, 300, "the ROBO evaluation to be under way")
        os.kill(victim["pid"], signal.SIGKILL)
        done = wait_for(
            lambda: finished(http, token, sub["id"]), 600, "the successor to finish", 1.0
        )
        assert done["verdict"] == "scored", done["message"]
        assert done["score"] == pytest.approx(100.0, abs=1e-6)
        view = http.get(f"/api/v1/submissions/{sub['id']}", headers=org).json()
        [evaluation] = view["evaluations"]  # one evaluation, recorded once
        assert evaluation["attempts"] == 2
        assert evaluation["lease_owner"] != victim["id"]
        assert len(view["systems"]) == 12
        audit = http.get(
            "/api/v1/admin/audit",
            params={"subject": f"evaluation:{evaluation['id']}"},
            headers=org,
        ).json()
        actions = [e["action"] for e in reversed(audit)]
        assert actions == [
            "evaluation.claimed",
            "evaluation.requeued",
            "evaluation.claimed",
            "evaluation.finished",
        ]
        assert audit[-2]["details"]["why"] == "worker_exited"  # noticed at once, no lease wait
        workers = http.get("/api/v1/admin/workers", headers=org).json()
        assert any(w["alive"] and w["pid"] != victim["pid"] for w in workers)
    client = docker.from_env()
    left = [
        c.name
        for c in client.containers.list(all=True, filters={"label": "lbd.sandbox=1"})
        if c.labels.get("lbd.owner", "").startswith(f"{victim['pid']}:")
    ]
    client.close()
    assert left == []
