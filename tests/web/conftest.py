"""A real service for the page tests: SQLite with the migrations applied, the 2021 competition
loaded, three users, the FastAPI app of ``create_app`` driven by a TestClient, and a worker that
evaluates queued rows in-process when a test asks it to (the real CHEM evaluator)."""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import _repo_on_path  # noqa: F401  (before any project import)
import pytest
from fastapi.testclient import TestClient
from htmlcheck import check_html

from server.app import create_app
from server.bootstrap import load_competition, open_database
from server.context import ServiceContext
from server.db.models import ItemResult, Role
from server.queue.capabilities import Capabilities
from server.queue.worker import Worker
from server.services import accounts
from server.services.audit import SYSTEM
from server.settings import Settings
from server.web import queries
from simulators.bundle import default_bundle_path

AJOO = default_bundle_path() / "chem" / "prize_winners" / "1_Ajoo" / "submission.csv"


@dataclass
class Site:
    ctx: ServiceContext
    settings: Settings
    tokens: dict[str, str]
    worker: Worker
    clients: list[TestClient] = field(default_factory=list)

    def client(self, user: str | None = None) -> TestClient:
        """A browser: anonymous, or signed in through the sign-in form as ``user``."""
        client = TestClient(create_app(self.settings, context=self.ctx), follow_redirects=False)
        self.clients.append(client)
        if user is not None:
            response = client.post("/sign-in", data={"token": self.tokens[user], "next": "/me"})
            assert response.status_code == 303, response.text
            assert "lbd_session" in client.cookies
        return client

    def api(self) -> TestClient:
        client = TestClient(create_app(self.settings, context=self.ctx))
        self.clients.append(client)
        return client

    @contextmanager
    def recorded_items(self, sid: int) -> Iterator[list[ItemResult]]:
        """The per-item rows, series loaded, of the evaluation a submission's team sees; usable
        inside the ``with`` (they are read in one read-only session)."""
        with self.ctx.db.read() as session:
            submission = queries.submission_with_context(session, sid)
            assert submission is not None
            evaluation = queries.evaluation_for(session, submission, organizer=False)
            assert evaluation is not None
            yield queries.item_results(session, evaluation.id, with_series=True)

    def run_queue(self) -> int:
        """Evaluate every queued row now; returns how many were recorded."""
        n = 0
        while self.worker.process() is not None:
            n += 1
        return n


@pytest.fixture
def site(tmp_path: Path) -> Iterator[Site]:
    settings = Settings(
        data_dir=tmp_path / "data",
        database_url=f"sqlite:///{tmp_path / 'lbd.sqlite3'}",
        workers=0,
    )
    settings.data_dir.mkdir(parents=True)
    db = open_database(settings)
    load_competition(db, settings)
    tokens = {}
    with db.write() as session:
        for name, role, team in (
            ("olga", Role.ORGANIZER, None),
            ("alice", Role.PARTICIPANT, "Team <Alice> & co"),
            ("bob", Role.PARTICIPANT, "bobcats"),
        ):
            _, tokens[name] = accounts.create_user(session, name, role, team, SYSTEM)
    ctx = ServiceContext.build(settings, db=db)
    worker = Worker(db, settings, Capabilities(None, "tests: CHEM only"), worker_id="test-worker")
    worker.register()
    worker.warm_up()  # as a real worker: evaluators imported, the plot process started
    worker.start_heartbeat()  # and its lease renewed while it evaluates and draws
    built = Site(ctx, settings, tokens, worker)
    try:
        yield built
    finally:
        worker.stop_heartbeat()
        for client in built.clients:
            client.close()
        db.dispose()


def csrf_of(html: str) -> str:
    found = re.search(r'name="csrf" value="([0-9a-f]{64})"', html)
    assert found, "the page has no CSRF field"
    return found.group(1)


def valid_page(response: object) -> str:
    """The HTML of a response, after checking it is an HTML page that passes the checker."""
    html: str = response.text  # type: ignore[attr-defined]
    assert response.headers["content-type"].startswith("text/html")  # type: ignore[attr-defined]
    assert check_html(html) == []
    return html
