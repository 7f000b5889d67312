"""A throwaway lbd-eval compose stack for the acceptance tests, driven as an operator would.

Everything goes through the real interfaces: `docker compose` with docker-compose.yml and an
env file (random passwords, a free loopback port, short leases), the HTTP API and pages on the
published port, `lbd admin` inside the api container, `docker kill` on a worker. Only loopback
and the stack's own container addresses are ever contacted.
"""

from __future__ import annotations

import io
import json
import re
import secrets
import socket
import subprocess
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
from deploy_support import COMPOSE_FILE, REPO

TERMINAL_STATES = {"done", "cancelled"}


def free_port(address: str = "127.0.0.1") -> int:
    with socket.socket() as sock:
        sock.bind((address, 0))
        return int(sock.getsockname()[1])


def zip_dir(path: Path, extra: dict[str, str] | None = None) -> bytes:
    """A submission zip of the files in ``path``, ``extra`` (name -> text) added or replacing."""
    extra = extra or {}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for file in sorted(path.iterdir()):
            if file.is_file() and file.name not in extra:
                zf.write(file, file.name)
        for name, text in extra.items():
            zf.writestr(name, text)
    return buf.getvalue()


@dataclass
class Stack:
    compose: list[str]
    project: str
    env_file: Path
    port: int
    work_dir: Path
    #: docker-compose.yml and the overrides this host runs with
    files: tuple[Path, ...] = (COMPOSE_FILE,)
    tokens: dict[str, str] = field(default_factory=dict)
    #: host names (= short container ids) of every worker container seen, for the cleanup
    worker_hosts: set[str] = field(default_factory=set)

    # -- compose ----------------------------------------------------------------------------

    def _cmd(self, args: tuple[str, ...]) -> list[str]:
        cmd = [*self.compose, "-p", self.project, "--project-directory", str(REPO)]
        for file in self.files:
            cmd += ["-f", str(file)]
        return [*cmd, "--env-file", str(self.env_file), *args]

    def run(
        self, *args: str, check: bool = True, timeout: float = 300
    ) -> subprocess.CompletedProcess[str]:
        proc = subprocess.run(
            self._cmd(args), capture_output=True, text=True, timeout=timeout, check=False
        )
        if check and proc.returncode != 0:
            raise AssertionError(f"{' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
        return proc

    def run_bytes(self, *args: str, stdin: bytes | None = None, timeout: float = 300) -> bytes:
        """Like :meth:`run` with binary stdin/stdout (a database dump through `exec -T`)."""
        proc = subprocess.run(
            self._cmd(args), input=stdin, capture_output=True, timeout=timeout, check=False
        )
        if proc.returncode != 0:
            raise AssertionError(f"{' '.join(args)} failed ({proc.returncode}):\n{proc.stderr!r}")
        return proc.stdout

    def up(self, *extra: str) -> None:
        self.run("up", "-d", "--wait", "--wait-timeout", "240", *extra, timeout=300)
        self.container_ids("worker")

    def container_ids(self, service: str) -> list[str]:
        ids = self.run("ps", "-q", "--no-trunc", service).stdout.split()
        if service == "worker":
            self.worker_hosts.update(i[:12] for i in ids)
        return ids

    def check_workers(self) -> None:
        """Fail at once, with its log, when a worker is in a restart loop (it cannot start)."""
        out = self.run("ps", "-a", "--format", "{{.Name}} {{.State}}", "worker").stdout
        looping = [line.split()[0] for line in out.splitlines() if "restarting" in line]
        if looping:
            raise AssertionError(f"{looping} restarting:\n{self.logs('worker')[-3000:]}")

    def logs(self, service: str) -> str:
        return self.run("logs", "--no-color", service).stdout

    def admin_token(self, name: str, team: str, role: str) -> str:
        proc = self.run(
            "exec", "-T", "api", "lbd", "admin", "create-user", name, "--team", team,
            "--role", role,
        )  # fmt: skip
        return proc.stdout.strip().splitlines()[-1]

    def organizer_token(self) -> str:
        match = re.search(r"shown only this once: (\S+)", self.logs("api"))
        assert match, "the api printed no organizer token at first start"
        return match.group(1)

    # -- HTTP -------------------------------------------------------------------------------

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def http(self, token: str | None = None) -> httpx.Client:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.base_url, headers=headers, timeout=30)

    def phase_ids(self, token: str) -> dict[tuple[str, str], int]:
        with self.http(token) as client:
            slug = client.get("/api/v1/competitions").raise_for_status().json()[0]["slug"]
            comp = client.get(f"/api/v1/competitions/{slug}").raise_for_status().json()
        return {
            (track["name"], phase["name"]): phase["id"]
            for track in comp["tracks"]
            for phase in track["phases"]
        }

    def upload(self, token: str, phase_id: int, filename: str, data: bytes) -> dict[str, Any]:
        with self.http(token) as client:
            response = client.post(
                f"/api/v1/phases/{phase_id}/submissions", files={"file": (filename, data)}
            )
        assert response.status_code == 201, response.text
        body: dict[str, Any] = response.json()
        return body

    def submission(self, token: str, submission_id: int) -> dict[str, Any]:
        with self.http(token) as client:
            body: dict[str, Any] = (
                client.get(f"/api/v1/submissions/{submission_id}").raise_for_status().json()
            )
        return body

    def wait_for(
        self,
        token: str,
        submission_id: int,
        until: Callable[[dict[str, Any]], bool],
        *,
        timeout: float,
        what: str,
    ) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        last: dict[str, Any] = {}
        while time.monotonic() < deadline:
            last = self.submission(token, submission_id)
            if until(last):
                return last
            self.check_workers()
            time.sleep(1)
        raise AssertionError(
            f"submission {submission_id} not {what} after {timeout:.0f} s: "
            f"{json.dumps({k: last.get(k) for k in ('state', 'progress', 'verdict', 'message', 'evaluations')}, default=str)[:3000]}"
        )

    def wait_done(self, token: str, submission_id: int, timeout: float = 600) -> dict[str, Any]:
        return self.wait_for(
            token,
            submission_id,
            lambda s: s["state"] in TERMINAL_STATES,
            timeout=timeout,
            what="finished",
        )


def env_file_text(project: str, port: int, **extra: str) -> str:
    values = {
        "POSTGRES_PASSWORD": secrets.token_hex(16),
        "REDIS_PASSWORD": secrets.token_hex(16),
        "LBD_PROJECT": project,
        "LBD_HTTP_BIND": "127.0.0.1",
        "LBD_HTTP_PORT": str(port),
        **extra,
    }
    return "".join(f"{k}={v}\n" for k, v in values.items())
