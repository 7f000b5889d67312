"""Every operation of ``/openapi.json`` fuzzed by schemathesis, as an organizer and as a
participant, on SQLite and PostgreSQL (issue 12 item 11): no server error, and every response
conforms to the document (status code, media type, headers, body schema; 405 with ``Allow``;
an operation that needs a token refuses a request without one).

Bounded: 30 examples per operation and role (hypothesis, derandomized: the same cases every
run), schemathesis' default phases (examples, coverage, fuzzing). Each role's token is
replaced when it stops working, so an operation that revokes tokens (``POST /tokens/{id}/revoke`` with a lucky id)
(or deactivates a user) cannot turn the rest of the run into 401s: a token refused as unknown
is replaced, its user activated again.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import schemathesis
from conftest import _empty_postgres
from hypothesis import HealthCheck, settings
from schemathesis.checks import positive_data_acceptance
from sqlalchemy import select

from server.app import create_app
from server.bootstrap import first_organizer, load_competition
from server.db.engine import Database
from server.db.models import Role, User
from server.services import accounts
from server.services.audit import Actor
from server.settings import Settings
from tests.support.dispatch import RecordingDispatcher

pytestmark = pytest.mark.slow


@dataclass
class Api:
    app: Any
    db: Database
    users: dict[str, int]
    tokens: dict[str, str] = field(default_factory=dict)

    def token(self, role: str) -> str:
        """The role's token, issued in the database (not through the API) when there is none."""
        if role not in self.tokens:
            with self.db.write() as session:
                user = session.get(User, self.users[role])
                assert user is not None
                if not user.active:  # the run deactivated it (POST /users/{id}/deactivate)
                    accounts.activate_user(session, user.id, Actor("tests"))
                _, self.tokens[role] = accounts.issue_token(
                    session, user, "schemathesis", Actor("tests")
                )
        return self.tokens[role]

    def revoked(self, role: str, response: Any) -> None:
        """Forget a token the run itself revoked (``POST /tokens/{id}/revoke`` with its id, or
        ``POST /users/{id}/deactivate``)."""
        if response.status_code == 401 and b"invalid_token" in response.content:
            self.tokens.pop(role, None)


@pytest.fixture(
    scope="module", params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)]
)
def api(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory, sqlite_template: Path
) -> Iterator[Api]:
    data_dir = tmp_path_factory.mktemp("schemathesis")
    if request.param == "sqlite":
        path = data_dir / "lbd.sqlite3"
        shutil.copyfile(sqlite_template, path)
        url = f"sqlite:///{path}"
    else:
        url = request.getfixturevalue("postgres_url")
        _empty_postgres(url)
    settings_ = Settings(database_url=url, data_dir=data_dir, workers=0)
    db = Database(url)
    load_competition(db, settings_)
    with db.write() as session:
        first_organizer(session)
        participant, _ = accounts.create_user(
            session, "alice", Role.PARTICIPANT, "ajoo", Actor("tests")
        )
        users = {
            "organizer": session.scalar(select(User.id).where(User.name == "organizer")),
            "participant": participant.id,
        }
    app = create_app(settings_, database=db, dispatcher=RecordingDispatcher())
    BACKEND.app = app
    yield Api(app, db, {k: int(v) for k, v in users.items() if v is not None})
    db.dispose()


class _Backend:
    """The ASGI app under test: whichever backend's app the ``api`` fixture set (schemathesis
    loads the document at import, before any database exists; the document needs none)."""

    def __init__(self) -> None:
        spec_only = Settings(database_url="sqlite://", data_dir=Path("/nonexistent"), workers=0)
        self.app: Any = create_app(spec_only, dispatcher=RecordingDispatcher())

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        await self.app(scope, receive, send)


BACKEND = _Backend()
schema = schemathesis.openapi.from_asgi("/openapi.json", BACKEND)


@schema.parametrize()
@settings(
    max_examples=30,
    derandomize=True,
    deadline=None,
    suppress_health_check=list(HealthCheck),
)
def test_the_api_conforms_to_its_document(case: Any, api: Api) -> None:
    excluded = []
    if (case.method, case.operation.path) == ("POST", "/api/v1/phases/{phase_id}/submissions"):
        # the document says "a file"; whether it is a CHEM CSV or a ROBO zip that keeps every
        # rule is the upload's own validation (422 naming the rule), not the schema's
        excluded.append(positive_data_acceptance)
    if (case.method, case.operation.path) == ("POST", "/api/v1/competitions"):
        # a string names a directory; whether a verified bundle is there is the server's check
        excluded.append(positive_data_acceptance)
    for role in ("organizer", "participant"):  # the same case, sent with each role's token
        response = case.call_and_validate(
            headers={"Authorization": f"Bearer {api.token(role)}"}, excluded_checks=excluded
        )
        api.revoked(role, response)
