"""What the browser tests share: `lbd serve` in a subprocess on a fresh data directory (SQLite, one
embedded worker, the real evaluators; ROBO on the local runner, allowed explicitly because every
controller these tests upload is our own), Debian's Chromium through Playwright, and helpers that
drive pages as a person would."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
from _repo_on_path import REPO
from playwright.sync_api import Browser, Page

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
SHOTS = REPO / "test-artifacts" / "screenshots"


def chromium_path() -> str:
    return os.environ.get("LBD_TEST_CHROMIUM") or "/usr/bin/chromium"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Server:
    url: str
    env: dict[str, str]
    organizer_token: str
    process: subprocess.Popen[str]

    def create_user(self, name: str, team: str) -> str:
        out = subprocess.run(
            [sys.executable, "-m", "server.cli.main", "admin", "create-user", name, "--team", team, "--role", "participant"],
            env=self.env, capture_output=True, text=True, check=True, timeout=60, cwd=REPO,
        )  # fmt: skip
        return out.stdout.strip().splitlines()[-1]


@contextmanager
def serve(data: Path) -> Iterator[Server]:
    """`lbd serve` on ``data`` until the block ends."""
    port = free_port()
    env = {
        **os.environ,
        "LBD_DATA_DIR": str(data),
        "LBD_WORKERS": "1",
        "LBD_PORT": str(port),
        "LBD_HOST": "127.0.0.1",
        "LBD_POLL_SECONDS": "0.2",
        "LBD_HEARTBEAT_SECONDS": "1",  # progress reaches the database with each heartbeat
        # ROBO runs our own trusted controllers here: the local runner is explicitly allowed
        "LBD_RUNNER": "local",
        "LBD_ALLOW_LOCAL_RUNNER": "true",
        "PYTHONUNBUFFERED": "1",
    }
    log = (data / "serve.log").open("w")
    process = subprocess.Popen(
        [sys.executable, "-m", "server.cli.main", "serve"],
        env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=log, text=True, start_new_session=True,
    )  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    try:
        assert process.stdout is not None
        deadline = time.monotonic() + 90
        line = process.stdout.readline()
        match = re.search(r"(lbd_[A-Za-z0-9_-]+)", line)
        assert match, f"no organizer token printed: {line!r}"
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{url}/healthz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.3)
        else:
            pytest.fail("lbd serve did not answer /healthz: " + (data / "serve.log").read_text())
        yield Server(url, env, match.group(1), process)
    finally:
        process.terminate()
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)
        log.close()


@contextmanager
def chromium() -> Iterator[Browser]:
    from playwright.sync_api import sync_playwright

    SHOTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        instance = p.chromium.launch(
            executable_path=chromium_path(), args=CHROMIUM_ARGS, headless=True
        )
        try:
            yield instance
        finally:
            instance.close()


def shot(page: Page, name: str) -> None:
    page.screenshot(path=str(SHOTS / f"{name}.png"), full_page=True)


def signed_in_http(server: Server, token: str) -> httpx.Client:
    client = httpx.Client(base_url=server.url, follow_redirects=False, timeout=60)
    assert client.post("/sign-in", data={"token": token}).status_code == 303
    return client


def csrf(client: httpx.Client, path: str = "/me") -> str:
    found = re.search(r'name="csrf" value="([0-9a-f]{64})"', client.get(path).text)
    assert found, f"no form token on {path}"
    return found.group(1)


def form_upload(client: httpx.Client, track: str, phase: str | int, data: bytes, name: str) -> int:
    """An upload through /me's form; returns the new submission's id. ``phase`` is a phase id, or
    a name of the first competition's phase (the form's value before phases were picked by id)."""
    response = client.post(
        "/me/submissions",
        data={
            "csrf": csrf(client),
            "phase": str(phase) if isinstance(phase, int) else f"{track}/{phase}",
        },
        files={"file": (name, data, "application/octet-stream")},
    )
    assert response.status_code == 303, response.text[:2000]
    return int(response.headers["location"].rsplit("/", 1)[1])


def wait_done(client: httpx.Client, sid: int, timeout: float = 300) -> dict[str, object]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = client.get(f"/submissions/{sid}/progress.json").json()
        if status["state"] in ("done", "cancelled"):
            return status  # type: ignore[no-any-return]
        time.sleep(0.3)
    pytest.fail(f"submission {sid} did not finish")


def sign_in(page: Page, server: Server, token: str) -> None:
    page.goto(f"{server.url}/sign-in")
    page.get_by_label("API token").fill(token)
    page.get_by_role("button", name="Sign in").click()
    page.wait_for_url(f"{server.url}/me")


def images_loaded(page: Page, timeout: float = 120_000) -> None:
    """Every image of the page loaded (lazy ones made eager first: a full-page screenshot and a
    size check need them all)."""
    page.evaluate(
        "document.querySelectorAll('img[loading=lazy]').forEach(i => i.loading = 'eager')"
    )
    page.wait_for_function(
        "() => [...document.images].every(i => i.complete && i.naturalWidth > 0)", timeout=timeout
    )


def page_overflow(page: Page) -> int:
    """How many CSS pixels the page is wider than its viewport (0: it fits)."""
    width: int = page.evaluate(
        "Math.max(document.documentElement.scrollWidth, document.body.scrollWidth)"
        " - document.documentElement.clientWidth"
    )
    return width


def tab_to(page: Page, selector: str, limit: int = 80) -> None:
    """Press Tab until the focused element matches ``selector`` (keyboard only, no clicks)."""
    for _ in range(limit):
        page.keyboard.press("Tab")
        if page.evaluate(
            "s => document.activeElement && document.activeElement.matches(s)", selector
        ):
            return
    focused = page.evaluate("document.activeElement && document.activeElement.outerHTML")
    pytest.fail(f"Tab never reached {selector} (focus is on {focused})")
