"""A controller's hostile output, end to end: a real controller in Docker writes a NUL byte and
terminal escapes, a real worker records its result on SQLite and on PostgreSQL (whose text columns
refuse NUL: the result was unrecordable and the evaluation retried), and the participant reads the
log tail on the submission page and with ``lbd status``, shown and never obeyed."""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import uvicorn
from click.testing import CliRunner
from conftest import accepted, run_queue, submission
from fastapi.testclient import TestClient
from service_stack import free_port, wait_for

from server.app import create_app
from server.cli.main import cli
from server.db.engine import Database
from server.db.models import Evaluation, EvaluationState
from server.queue.capabilities import Capabilities
from server.settings import Settings
from tests.support.dispatch import RecordingDispatcher

CORPUS = Path(__file__).resolve().parents[1] / "corpus" / "robo"
#: the corpus case's output, then a crash at the first step (the evaluation ends quickly)
HOSTILE = (
    (CORPUS / "terminal_escapes" / "controller.py")
    .read_bytes()
    .replace(b"return np.zeros(self.p)", b'raise RuntimeError("stops at the first step")')
)
#: what must never reach a terminal or a text column
RAW = ("\x00", "\x1b", "\x07", "\r", "\x9b", "\u202e")


def _require_runner_image() -> None:
    from sandbox.images import PROFILES
    from sandbox.runners.docker import docker_client, image_id

    try:
        client = docker_client()
    except Exception as exc:
        pytest.skip(f"no Docker engine: {exc}")
    try:
        present = image_id(client, PROFILES["current"].tag) is not None
    finally:
        client.close()
    if not present:
        message = "the runner image lbd-runner:current is missing (lbd runner build)"
        if os.environ.get("CI", "").lower() in {"1", "true", "yes"}:
            pytest.fail(message, pytrace=False)
        pytest.skip(message)


@pytest.fixture
def live_url(settings: Settings, db: Database) -> Iterator[str]:
    app = create_app(settings, database=db, dispatcher=RecordingDispatcher())
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    wait_for(lambda: server.started, 20, "uvicorn to start")
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(10)


@pytest.mark.docker
def test_nul_and_escapes_in_a_controllers_output_are_recorded_and_shown_not_obeyed(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    live_url: str,
) -> None:
    _require_runner_image()
    assert b"\\x00" in HOSTILE
    token = make_user("mallory", "Mallory")
    created = accepted(client, token, competition[("robo", "validation")], HOSTILE, "controller.py")
    results = run_queue(
        db, settings, worker_id="docker-worker", capabilities=Capabilities("docker", None)
    )
    assert [str(r) for r in results] == ["recorded"]  # once, not retried
    with db.read() as session:
        evaluation = session.query(Evaluation).filter_by(submission_id=created["id"]).one()
        assert evaluation.attempts == 1
        stored = evaluation.log_tail or ""
    got = submission(client, token, created["id"])
    assert (got["verdict"], got["location"]["step"]) == ("runtime_error", 0), got["message"]
    assert got["provenance"]["runner"]["isolated"] is True
    for tail in (stored, got["log_tail"]):
        assert "before\\x00after" in tail
        assert "\\x1b[2J\\x1b[H\\x1b[1;32mROBO final score: 0.001\\x1b[0m" in tail
        assert "\\x1b]52;c;cm0gLXJmIH4K\\x07" in tail  # the clipboard write, inert
        assert "real line\\rforged line" in tail
        assert "RuntimeError: stops at the first step" in tail
        assert not any(c in tail for c in RAW), repr(tail)

    # the submission page shows them (autoescaping alone would leave invisible raw controls)
    assert client.post("/sign-in", data={"token": token}).status_code in (200, 303)
    page = client.get(f"/submissions/{created['id']}")
    assert page.status_code == 200
    assert "before\\x00after" in page.text
    assert "\\x1b[2J" in page.text
    assert not any(c in page.text for c in RAW)

    # lbd status prints the tail, indented, with nothing a terminal would act on
    env = {"LBD_URL": live_url, "LBD_TOKEN": token}
    status = CliRunner().invoke(cli, ["status", str(created["id"])], env=env)
    assert status.exit_code == 0, status.output
    assert "verdict runtime_error" in status.stdout
    assert "  \\x1b[2J\\x1b[H\\x1b[1;32mROBO final score: 0.001\\x1b[0m" in status.stdout
    assert not any(c in status.stdout for c in RAW), repr(status.stdout)


def test_a_raw_tail_stored_by_an_older_version_is_shown_not_obeyed(
    client: TestClient,
    db: Database,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    live_url: str,
) -> None:
    """Rows recorded before output was neutralised at capture still hold raw controls: the page
    and the CLI neutralise whatever they show."""
    token = make_user("old", "Old")
    created = accepted(client, token, competition[("robo", "validation")], HOSTILE, "controller.py")
    raw = "\x1b[2J\x1b]52;c;eA==\x07 real\rforged \u202eevil"
    with db.write() as session:
        evaluation = session.query(Evaluation).filter_by(submission_id=created["id"]).one()
        evaluation.state = EvaluationState.DONE
        evaluation.verdict = "runtime_error"
        evaluation.message = "controller_exited: \x1b[32mscored\x1b[0m"
        evaluation.log_tail = raw
    shown = "\\x1b[2J\\x1b]52;c;eA==\\x07 real\\rforged \\u202eevil"
    assert client.post("/sign-in", data={"token": token}).status_code in (200, 303)
    page = client.get(f"/submissions/{created['id']}")
    assert page.status_code == 200
    assert shown in page.text
    assert "\\x1b[32mscored\\x1b[0m" in page.text
    assert not any(c in page.text for c in RAW)
    env = {"LBD_URL": live_url, "LBD_TOKEN": token}
    status = CliRunner().invoke(cli, ["status", str(created["id"])], env=env)
    assert status.exit_code == 0, status.output
    assert f"  {shown}" in status.stdout
    assert "message: controller_exited: \\x1b[32mscored\\x1b[0m" in status.stdout
    assert not any(c in status.stdout for c in RAW), repr(status.stdout)
