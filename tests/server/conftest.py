"""Fixtures for the service tests: a migrated database on SQLite and on PostgreSQL, the app, users.

Every test that takes ``db`` (directly or through ``client``) runs twice: on a fresh SQLite file
(copied from one migrated template) and on a PostgreSQL database created for this test session
(marker ``postgres``; ``LBD_TEST_POSTGRES_URL`` names the server, tables are emptied per test).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text
from tests_server_helpers import auth

from server.app import create_app
from server.bootstrap import first_organizer, load_competition
from server.db import migrate
from server.db.base import Base
from server.db.engine import Database
from server.queue.capabilities import Capabilities
from server.queue.worker import Worker
from server.settings import Settings
from simulators.bundle import default_bundle_path
from tests.support.dispatch import RecordingDispatcher
from tests.support.scratch_database import scratch_database

BUNDLE = default_bundle_path()
AJOO = BUNDLE / "chem" / "prize_winners" / "1_Ajoo" / "submission.csv"


@pytest.fixture(scope="session")
def sqlite_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("template") / "template.sqlite3"
    db = Database(f"sqlite:///{path}")
    migrate.upgrade(db.engine)
    db.dispose()
    return path


@pytest.fixture(scope="session")
def postgres_url() -> Iterator[str]:
    """A PostgreSQL database of its own for this test session, migrated, dropped at the end."""
    base = os.environ.get("LBD_TEST_POSTGRES_URL")
    if not base:
        pytest.skip("LBD_TEST_POSTGRES_URL is not set")
    with scratch_database(base, "lbd_test") as url:
        db = Database(url)
        migrate.upgrade(db.engine)
        db.dispose()
        yield url


def _empty_postgres(url: str) -> None:
    engine = create_engine(url)
    names = ", ".join(f'"{t.name}"' for t in Base.metadata.sorted_tables)
    with engine.begin() as conn:
        conn.execute(text(f"TRUNCATE {names} RESTART IDENTITY CASCADE"))
    engine.dispose()


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def database_url(request: pytest.FixtureRequest, tmp_path: Path, sqlite_template: Path) -> str:
    if request.param == "sqlite":
        path = tmp_path / "lbd.sqlite3"
        shutil.copyfile(sqlite_template, path)
        return f"sqlite:///{path}"
    url: str = request.getfixturevalue("postgres_url")
    _empty_postgres(url)
    return url


def make_settings(database_url: str, data_dir: Path, **overrides: Any) -> Settings:
    values: dict[str, Any] = {
        "database_url": database_url,
        "data_dir": data_dir,
        "workers": 0,
        "lease_seconds": 30.0,
        "heartbeat_seconds": 0.2,
        "poll_seconds": 0.1,
        "janitor_seconds": 0.2,
        "keep_curves": True,
        **overrides,
    }
    return Settings(**values)


@pytest.fixture
def settings(database_url: str, tmp_path: Path) -> Settings:
    return make_settings(database_url, tmp_path / "data")


@pytest.fixture
def db(settings: Settings) -> Iterator[Database]:
    database = Database(settings.resolved_database_url())
    yield database
    database.dispose()


@pytest.fixture
def competition(db: Database, settings: Settings) -> dict[tuple[str, str], int]:
    """The 2021 competition loaded; returns (track, phase) -> phase id."""
    loaded = load_competition(db, settings)
    with db.read() as session:
        from sqlalchemy import select

        from server.db.models import Phase, Track

        rows = session.execute(
            select(Track.name, Phase.name, Phase.id)
            .join(Phase, Phase.track_id == Track.id)
            .where(Track.competition_id == loaded.id)
        ).all()
    return {(t, p): pid for t, p, pid in rows}


@pytest.fixture
def dispatcher() -> RecordingDispatcher:
    return RecordingDispatcher()


@pytest.fixture
def client(
    settings: Settings,
    db: Database,
    competition: dict[tuple[str, str], int],
    dispatcher: RecordingDispatcher,
) -> Iterator[TestClient]:
    app = create_app(settings, database=db, dispatcher=dispatcher)
    with TestClient(app) as test_client:
        yield test_client


@pytest.fixture
def organizer(db: Database, competition: dict[tuple[str, str], int]) -> str:
    with db.write() as session:
        token = first_organizer(session)
    assert token is not None
    return token


@pytest.fixture
def make_user(client: TestClient, organizer: str) -> Callable[..., str]:
    """Create a user through the API (as the organizer); returns its token."""

    def create(name: str, team: str | None = None, role: str = "participant") -> str:
        body: dict[str, Any] = {"name": name, "role": role}
        if team is not None:
            body["team"] = team
        response = client.post("/api/v1/users", json=body, headers=auth(organizer))
        assert response.status_code == 201, response.text
        token: str = response.json()["token"]
        return token

    return create


CHEM_ONLY = Capabilities(robo_runner=None, robo_problem="tests: no runner")


def run_queue(
    db: Database, settings: Settings, *, worker_id: str = "test-worker", **kwargs: Any
) -> list[Any]:
    """Process queued evaluations in this process with a real Worker (heartbeat included) until
    the queue is empty."""
    worker = Worker(
        db, settings, kwargs.pop("capabilities", CHEM_ONLY), worker_id=worker_id, **kwargs
    )
    worker.register()
    worker.start_heartbeat()  # as a real worker: a long evaluation keeps its lease
    try:
        results = []
        while (result := worker.process()) is not None:
            results.append(result)
    finally:
        worker.stop_heartbeat()
    return results


def upload(
    client: TestClient, token: str, phase_id: int, data: bytes, filename: str = "submission.csv"
) -> Any:
    return client.post(
        f"/api/v1/phases/{phase_id}/submissions",
        files={"file": (filename, data, "text/csv")},
        headers=auth(token),
    )


def accepted(
    client: TestClient, token: str, phase_id: int, data: bytes, filename: str = "submission.csv"
) -> dict[str, Any]:
    """Upload through the API, which must accept it (201); returns the new submission."""
    response = upload(client, token, phase_id, data, filename)
    assert response.status_code == 201, response.text
    body: dict[str, Any] = response.json()
    return body


def submission(client: TestClient, token: str, sid: int) -> dict[str, Any]:
    """The submission as ``token``'s user reads it through the API."""
    body: dict[str, Any] = client.get(f"/api/v1/submissions/{sid}", headers=auth(token)).json()
    return body


@dataclass(frozen=True)
class ChemFiles:
    ajoo: bytes
    zero: bytes


@pytest.fixture(scope="session")
def chem_files() -> ChemFiles:
    """Ajoo's prize-winning file and an every-U-is-0.0 file built from the template."""
    template = (BUNDLE / "chem" / "starter_kit" / "submission_template.csv").read_text()
    lines = template.splitlines()
    header = lines[0].split(",")
    u_cols = [i for i, name in enumerate(header) if name.startswith("U")]
    out = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        for i in u_cols:
            cells[i] = "0.0"
        out.append(",".join(cells))
    return ChemFiles(ajoo=AJOO.read_bytes(), zero=("\n".join(out) + "\n").encode())
