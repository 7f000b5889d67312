"""Choosing the submission that counts (``select``) ends when the phase closes and when its
results are published: a clear 409 problem, and the ranking stays what it was."""

from __future__ import annotations

from collections.abc import Callable
from datetime import UTC, datetime, timedelta

from conftest import ChemFiles, accepted, run_queue
from fastapi.testclient import TestClient
from tests_server_helpers import PROBLEM, auth

from server.db.engine import Database
from server.settings import Settings


def counted(client: TestClient, token: str, phase: int) -> list[int]:
    board = client.get(f"/api/v1/phases/{phase}/leaderboard", headers=auth(token)).json()
    return [row["submission_id"] for row in board["rows"]]


def test_select_is_refused_after_publication_and_after_the_phase_closed(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    phase = competition[("chem", "final")]
    changed = client.patch(
        f"/api/v1/phases/{phase}", json={"counting_rule": "selected"}, headers=auth(organizer)
    )
    assert changed.status_code == 200, changed.text
    token = make_user("sel", "Selectors")
    good = accepted(client, token, phase, chem_files.ajoo)["id"]
    worse = accepted(client, token, phase, chem_files.zero)["id"]
    run_queue(db, settings)
    assert client.post(f"/api/v1/submissions/{good}/select", headers=auth(token)).status_code == 200

    published = client.post(f"/api/v1/phases/{phase}/publish", headers=auth(organizer))
    assert published.status_code == 200
    assert counted(client, token, phase) == [good]
    for who in (token, organizer):
        late = client.post(f"/api/v1/submissions/{worse}/select", headers=auth(who))
        assert late.status_code == 409, late.text
        assert late.headers["content-type"] == PROBLEM
        assert late.json()["code"] == "phase_published"
    assert counted(client, token, phase) == [good]

    client.post(f"/api/v1/phases/{phase}/publish?published=false", headers=auth(organizer))
    past = (datetime.now(UTC) - timedelta(days=2)).isoformat()
    yesterday = (datetime.now(UTC) - timedelta(days=1)).isoformat()
    closed = client.patch(
        f"/api/v1/phases/{phase}",
        json={"opens_at": past, "closes_at": yesterday},
        headers=auth(organizer),
    )
    assert closed.status_code == 200, closed.text
    after_close = client.post(f"/api/v1/submissions/{worse}/select", headers=auth(token))
    assert after_close.status_code == 409
    assert after_close.json()["code"] == "phase_closed"
    assert "closed" in after_close.json()["detail"]
    assert counted(client, organizer, phase) == [good]
    views = client.get(f"/api/v1/phases/{phase}/submissions", headers=auth(token)).json()
    assert {s["id"]: s["selected"] for s in views["items"]} == {good: True, worse: False}
