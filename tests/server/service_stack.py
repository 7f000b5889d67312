"""Real processes for the multi-process tests: a private ``redis-server``, ``lbd serve`` and
``lbd worker`` subprocesses, and helpers to wait on them (imported by name, like conftest)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
from tests_server_helpers import auth

LBD = Path(sys.executable).with_name("lbd")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def wait_for(check: Callable[[], Any], timeout: float, what: str, every: float = 0.25) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = check()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def stop_process(process: subprocess.Popen[Any], timeout: float = 30) -> None:
    if process.poll() is not None:
        return
    process.send_signal(signal.SIGTERM)
    try:
        process.wait(timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(10)


# ------------------------------------------------------------------------------ redis


@dataclass
class RedisServer:
    """A throwaway ``redis-server`` without persistence, on a port of its own."""

    port: int
    workdir: Path
    process: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> None:
        binary = shutil.which("redis-server")
        assert binary, "redis-server is not installed (scripts/services.sh installs it)"
        self.process = subprocess.Popen(
            [binary, "--port", str(self.port), "--bind", "127.0.0.1", "--save", "",
             "--appendonly", "no", "--dir", str(self.workdir)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        wait_for(self.ping, 20, f"redis-server on {self.port}")

    def ping(self) -> bool:
        import redis

        try:
            return bool(redis.Redis(port=self.port, socket_timeout=1).ping())
        except redis.RedisError:
            return False

    def kill(self) -> None:
        """SIGKILL: every message in it is gone."""
        if self.process is not None:
            self.process.kill()
            self.process.wait(10)
            self.process = None

    def restart(self) -> None:
        self.kill()
        self.start()

    def client(self) -> Any:
        import redis

        return redis.Redis(port=self.port, socket_timeout=5)


@contextmanager
def redis_server(workdir: Path) -> Iterator[RedisServer]:
    server = RedisServer(free_port(), workdir)
    server.start()
    try:
        yield server
    finally:
        server.kill()


# ------------------------------------------------------------------------------ lbd serve / worker


@dataclass
class Stack:
    """``lbd serve`` (queue=celery) and any number of ``lbd worker`` processes on one database."""

    data_dir: Path
    env: dict[str, str]
    url: str = ""
    organizer: str = ""
    serve: subprocess.Popen[str] | None = None
    workers: list[subprocess.Popen[str]] = field(default_factory=list)
    logs: list[Path] = field(default_factory=list)

    def start_serve(self, *args: str) -> None:
        port = free_port()
        log = self.data_dir / "serve.log"
        self.logs.append(log)
        with log.open("w") as err:
            self.serve = subprocess.Popen(
                [str(LBD), "serve", "--port", str(port), *args],
                env=self.env, stdout=subprocess.PIPE, stderr=err, text=True,
            )  # fmt: skip
        assert self.serve.stdout is not None
        line = self.serve.stdout.readline()
        assert "shown only this once" in line, line + log.read_text()
        self.organizer = line.rsplit(" ", 1)[-1].strip()
        self.url = f"http://127.0.0.1:{port}"

        def up() -> bool:
            try:
                return httpx.get(f"{self.url}/healthz", timeout=2).status_code == 200
            except httpx.HTTPError:
                return False

        wait_for(up, 60, "lbd serve to answer")

    def start_worker(self, *args: str, **env: str) -> subprocess.Popen[str]:
        log = self.data_dir / f"worker-{len(self.workers)}.log"
        self.logs.append(log)
        with log.open("w") as out:
            process = subprocess.Popen(
                [str(LBD), "worker", *args],
                env={**self.env, **env}, stdout=out, stderr=subprocess.STDOUT, text=True,
            )  # fmt: skip
        self.workers.append(process)
        wait_for(lambda: "ready." in log.read_text() or process.poll() is not None, 60,
                 "lbd worker to be ready")  # fmt: skip
        assert process.poll() is None, log.read_text()
        return process

    def http(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=60)

    def user(self, name: str, team: str) -> str:
        out = subprocess.run(
            [str(LBD), "admin", "create-user", name, "--team", team, "--json"],
            env=self.env, capture_output=True, text=True, check=True, timeout=60,
        )  # fmt: skip
        token: str = json.loads(out.stdout)["token"]
        return token

    def org(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.organizer}"}

    def dump_logs(self) -> str:
        return "\n".join(f"==== {p.name}\n{p.read_text()[-6000:]}" for p in self.logs if p.exists())

    def stop(self) -> None:
        for process in self.workers:
            stop_process(process, 60)
        if self.serve is not None:
            stop_process(self.serve, 60)


def stack_env(data_dir: Path, redis_url: str, **extra: str) -> dict[str, str]:
    return {
        **{k: v for k, v in os.environ.items() if k != "LBD_DATABASE_URL"},
        "LBD_DATA_DIR": str(data_dir),
        "LBD_QUEUE": "celery",
        "LBD_REDIS_URL": redis_url,
        "LBD_WORKERS": "0",
        "LBD_ROBO_JOBS": "1",
        # leases, heartbeats and the janitor keep their defaults: the chaos tests hold them to
        # "recovered within seconds, never a healthy evaluation taken away"
        "LBD_DISPATCH_TIMEOUT_SECONDS": "3",
        **extra,
    }


@contextmanager
def celery_stack(data_dir: Path, redis_url: str, **extra: str) -> Iterator[Stack]:
    stack = Stack(data_dir, stack_env(data_dir, redis_url, **extra))
    try:
        stack.start_serve()
        yield stack
    except BaseException:
        print(stack.dump_logs())
        raise
    finally:
        with suppress(Exception):
            stack.stop()


# ------------------------------------------------------------------------------ API helpers


def phase_id(http: httpx.Client, track: str, phase: str) -> int:
    response = http.get(f"/api/v1/competitions/lbd2021/tracks/{track}/phases/{phase}")
    found: int = response.json()["id"]
    return found


def submit(http: httpx.Client, token: str, phase: int, name: str, data: bytes) -> dict[str, Any]:
    response = http.post(
        f"/api/v1/phases/{phase}/submissions", files={"file": (name, data)}, headers=auth(token)
    )
    assert response.status_code == 201, response.text
    body: dict[str, Any] = response.json()
    return body


def submission(http: httpx.Client, token: str, sid: int) -> dict[str, Any]:
    """The submission as its owner reads it."""
    body: dict[str, Any] = http.get(f"/api/v1/submissions/{sid}", headers=auth(token)).json()
    return body


def finished(http: httpx.Client, token: str, sid: int) -> dict[str, Any] | None:
    body = submission(http, token, sid)
    return body if body["state"] == "done" else None


def wait_until_running(http: httpx.Client, token: str, sid: int) -> None:
    """Wait for the submission's evaluation to be running, so Redis can be stopped under it; an
    evaluation that is done first fails the test (it could not be interrupted)."""

    def running() -> bool:
        state = submission(http, token, sid)
        assert state["state"] != "done", "finished before Redis could be stopped"
        return bool(state["state"] == "running")

    wait_for(running, 60, "the evaluation to start", every=0.05)


def audit_actions(stack: Stack, http: httpx.Client, evaluation_id: int) -> list[str]:
    events = http.get(
        "/api/v1/admin/audit",
        params={"subject": f"evaluation:{evaluation_id}"},
        headers=stack.org(),
    ).json()
    return [e["action"] for e in reversed(events)]
