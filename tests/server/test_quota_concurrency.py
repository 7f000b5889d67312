"""Quota under concurrency, through a real HTTP server (PostgreSQL row locks; SQLite write
serialisation): 50 simultaneous uploads against a quota of 10 create exactly 10 submissions, and
10 simultaneous cancel-with-refund calls of one submission cancel it and refund it once."""

from __future__ import annotations

import socket
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
import uvicorn
from conftest import ChemFiles
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from tests_server_helpers import auth

from server.app import create_app
from server.db.engine import Database
from server.db.models import AuditEvent, Evaluation, QuotaCounter, Submission
from server.settings import Settings
from tests.support.dispatch import RecordingDispatcher


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@pytest.fixture
def live_url(
    settings: Settings, db: Database, competition: dict[tuple[str, str], int]
) -> Iterator[str]:
    """The app on a real uvicorn server in a thread (the API's thread pool runs requests at once);
    one user may have all 50 uploads in progress (the race is on the quota, not that cap)."""
    racing = settings.model_copy(update={"max_concurrent_uploads": 50})
    app = create_app(racing, database=db, dispatcher=RecordingDispatcher())
    port = _free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started:
        assert time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.02)
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    thread.join(10)


def test_fifty_concurrent_uploads_against_quota_ten_make_exactly_ten(
    live_url: str,
    client: TestClient,
    db: Database,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    phase = competition[("chem", "validation")]
    client.patch(f"/api/v1/phases/{phase}", json={"quota": 10}, headers=auth(organizer))
    token = make_user("rush", "Rush")
    barrier = threading.Barrier(50)

    def one(i: int) -> int:
        with httpx.Client(base_url=live_url, timeout=120) as http:
            barrier.wait()
            response = http.post(
                f"/api/v1/phases/{phase}/submissions",
                files={"file": (f"s{i}.csv", chem_files.ajoo, "text/csv")},
                headers=auth(token),
            )
            return response.status_code

    with ThreadPoolExecutor(max_workers=50) as pool:
        codes = Counter(pool.map(one, range(50)))
    assert codes == {201: 10, 429: 40}
    with db.read() as session:
        submissions = session.scalar(
            select(func.count(Submission.id)).where(Submission.phase_id == phase)
        )
        evaluations = session.scalar(
            select(func.count(Evaluation.id)).where(Evaluation.phase_id == phase)
        )
        used = session.scalar(select(QuotaCounter.used).where(QuotaCounter.phase_id == phase))
    assert (submissions, evaluations, used) == (10, 10, 10)


def test_ten_concurrent_cancels_with_refund_cancel_once_and_refund_once(
    live_url: str,
    client: TestClient,
    db: Database,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    """Ten organizers' cancel-with-refund calls of one submission at the same instant: one
    cancels and refunds one upload, the nine others are told it is already cancelled."""
    phase = competition[("chem", "validation")]
    token = make_user("twice", "Twice")
    ids = [
        client.post(
            f"/api/v1/phases/{phase}/submissions",
            files={"file": (f"s{i}.csv", chem_files.ajoo, "text/csv")},
            headers=auth(token),
        ).json()["id"]
        for i in range(4)
    ]
    victim = ids[1]
    barrier = threading.Barrier(10)

    def one(_: int) -> tuple[int, str]:
        with httpx.Client(base_url=live_url, timeout=120) as http:
            barrier.wait()
            response = http.post(
                f"/api/v1/submissions/{victim}/cancel",
                json={"refund": True},
                headers=auth(organizer),
            )
            return response.status_code, response.json().get("code", "")

    with ThreadPoolExecutor(max_workers=10) as pool:
        answers = Counter(pool.map(one, range(10)))
    assert answers == {(200, ""): 1, (409, "already_cancelled"): 9}
    with db.read() as session:
        used = session.scalar(select(QuotaCounter.used).where(QuotaCounter.phase_id == phase))
        charged = dict(
            session.execute(
                select(Submission.id, Submission.charged).where(Submission.phase_id == phase)
            ).all()
        )
        cancelled = session.scalar(
            select(func.count(AuditEvent.id)).where(
                AuditEvent.action == "submission.cancelled",
                AuditEvent.subject == f"submission:{victim}",
            )
        )
    assert used == 3
    assert charged == {i: i != victim for i in ids}
    assert cancelled == 1
