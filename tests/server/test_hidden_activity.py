"""A hidden phase (scores on publication, not published yet) shows the public no activity: the
leaderboard JSON (body and ETag), the board page and its status.json stay the same while teams
upload and evaluations run, and ``/metrics`` counts none of its evaluations unless asked with an
organizer's token. Once published, its activity is public like any other phase's."""

from __future__ import annotations

import re
from collections.abc import Callable

from conftest import ChemFiles, accepted, run_queue
from fastapi.testclient import TestClient
from tests_server_helpers import auth

from server.db.engine import Database
from server.settings import Settings
from server.web.session import COOKIE


def board(
    client: TestClient, phase: int, token: str | None = None
) -> tuple[dict[str, object], str]:
    headers = auth(token) if token else {}
    response = client.get(f"/api/v1/phases/{phase}/leaderboard", headers=headers)
    assert response.status_code == 200
    return response.json(), response.headers["etag"]


def metric(text: str, name: str, **labels: str) -> float:
    """The value of one sample in Prometheus text (0 when the sample is absent)."""
    rendered = ",".join(f'{k}="{v}"' for k, v in labels.items())
    pattern = "^" + re.escape(f"{name}{{{rendered}}}" if labels else name) + r" (\S+)$"
    found = re.search(pattern, text, re.MULTILINE)
    return float(found.group(1)) if found else 0.0


def browser(client: TestClient, token: str | None = None) -> TestClient:
    b = TestClient(client.app, follow_redirects=False)
    if token is not None:
        assert b.post("/sign-in", data={"token": token}).status_code == 303
        assert COOKIE in b.cookies
    return b


def test_a_hidden_phase_shows_no_activity_to_the_public(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    final, validation = competition[("chem", "final")], competition[("chem", "validation")]
    watcher, uploader = make_user("w", "Watchers"), make_user("u", "Uploaders")
    anon, signed_in, org_browser = (
        browser(client),
        browser(client, watcher),
        browser(client, organizer),
    )

    def public_views() -> list[object]:
        """Everything someone without an organizer's token can see of the final phase."""
        page = anon.get("/c/lbd2021/tracks/chem/phases/final").text
        live = re.search(r'data-live-active="(\d+)" data-live-version="([^"]*)"', page)
        assert live is not None
        return [
            board(client, final),
            board(client, final, watcher),
            anon.get("/c/lbd2021/tracks/chem/phases/final/status.json").json(),
            signed_in.get("/c/lbd2021/tracks/chem/phases/final/status.json").json(),
            live.groups(),
            "queued or running" in page,
        ]

    quiet = public_views()
    assert quiet[0][0]["hidden"] is True
    assert quiet[0][0]["active"] is None
    assert quiet[2]["active"] == 0
    metrics_before = client.get("/metrics").text

    accepted(client, uploader, final, chem_files.ajoo)
    accepted(client, uploader, final, chem_files.zero)
    assert public_views() == quiet
    public = client.get("/metrics").text
    assert metric(public, "lbd_queue_depth") == 0
    assert metric(public, "lbd_evaluations", track="chem", state="queued") == 0
    assert public == metrics_before
    full = client.get("/metrics", headers=auth(organizer)).text
    assert metric(full, "lbd_queue_depth") == 2
    assert metric(full, "lbd_evaluations", track="chem", state="queued") == 2
    # organizers see the activity everywhere
    assert board(client, final, organizer)[0]["active"] == 2
    assert org_browser.get("/c/lbd2021/tracks/chem/phases/final/status.json").json()["active"] == 2

    run_queue(db, settings)
    assert public_views() == quiet
    public = client.get("/metrics").text
    assert metric(public, "lbd_evaluations_finished", track="chem", verdict="scored") == 0
    assert metric(public, "lbd_evaluation_duration_seconds_count", track="chem") == 0
    full = client.get("/metrics", headers=auth(organizer)).text
    assert metric(full, "lbd_evaluations_finished", track="chem", verdict="scored") == 2
    # a participant's token is no organizer's: the public figures
    theirs = client.get("/metrics", headers=auth(watcher)).text
    assert metric(theirs, "lbd_evaluations_finished", track="chem", verdict="scored") == 0

    # a public phase's activity is public
    accepted(client, uploader, validation, chem_files.ajoo)
    public = client.get("/metrics").text
    assert metric(public, "lbd_queue_depth") == 1
    assert board(client, validation)[0]["active"] == 1
    run_queue(db, settings)

    # publication makes the final phase's results, and so its activity, public
    client.post(f"/api/v1/phases/{final}/publish", headers=auth(organizer))
    published, _ = board(client, final)
    assert (published["hidden"], published["active"]) == (False, 0)
    public = client.get("/metrics").text
    assert metric(public, "lbd_evaluations_finished", track="chem", verdict="scored") == 3
    accepted(client, uploader, final, chem_files.ajoo)
    assert board(client, final)[0]["active"] == 1
    assert anon.get("/c/lbd2021/tracks/chem/phases/final/status.json").json()["active"] == 1
