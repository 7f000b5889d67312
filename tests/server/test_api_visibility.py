"""Visibility: final-phase scores stay hidden from participants in EVERY endpoint until published;
promoting and publishing change what they see. Organizers always see everything."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from conftest import ChemFiles, run_queue, submission, upload
from fastapi.testclient import TestClient
from tests_server_helpers import auth

from server.db.engine import Database
from server.settings import Settings

HIDDEN_FIELDS = ("score", "message", "log_tail", "provenance")


def _hidden(sub: dict[str, Any]) -> bool:
    return (
        sub["scores_hidden"] is True
        and all(sub[f] is None for f in HIDDEN_FIELDS)
        and sub["systems"] == []
        and sub["summary"] == {}
        and sub["location"] == {}
    )


def test_final_scores_hidden_everywhere_until_published(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    token = make_user("p", "P")
    phase = competition[("chem", "final")]
    sid = upload(client, token, phase, chem_files.ajoo).json()["id"]
    run_queue(db, settings)
    items = client.get(f"/api/v1/submissions/{sid}/items", headers=auth(organizer)).json()
    item = items[0]["item"]

    def views(who: str | None) -> dict[str, Any]:
        headers = auth(who) if who else {}
        return {
            "one": client.get(f"/api/v1/submissions/{sid}", headers=headers),
            "list": client.get(f"/api/v1/phases/{phase}/submissions", headers=headers),
            "items": client.get(f"/api/v1/submissions/{sid}/items", headers=headers),
            "series": client.get(f"/api/v1/submissions/{sid}/items/{item}/series", headers=headers),
            "board": client.get(f"/api/v1/phases/{phase}/leaderboard", headers=headers),
            "phase": client.get(f"/api/v1/phases/{phase}", headers=headers),
        }

    hidden = views(token)
    one = hidden["one"].json()
    assert _hidden(one)
    assert (one["state"], one["verdict"]) == ("done", "scored")  # what happened is not secret
    assert _hidden(hidden["list"].json()["items"][0])
    assert (hidden["items"].status_code, hidden["items"].json()["code"]) == (403, "scores_hidden")
    assert (hidden["series"].status_code, hidden["series"].json()["code"]) == (403, "scores_hidden")
    board = hidden["board"].json()
    assert (board["hidden"], board["rows"]) == (True, [])
    assert hidden["phase"].json()["published"] is False
    anonymous = views(None)["board"].json()
    assert (anonymous["hidden"], anonymous["rows"]) == (True, [])
    assert "0.089" not in hidden["one"].text + hidden["list"].text + hidden["board"].text

    seen = views(organizer)
    assert seen["one"].json()["score"] is not None
    assert seen["board"].json()["rows"][0]["team"] == "P"
    assert seen["items"].status_code == 200
    assert len(seen["series"].json()["arrays"]["y"]) > 0

    assert client.post(f"/api/v1/phases/{phase}/publish", headers=auth(token)).status_code == 403
    published = client.post(f"/api/v1/phases/{phase}/publish", headers=auth(organizer))
    assert published.json()["published"] is True
    shown = views(token)
    assert shown["one"].json()["score"] == seen["one"].json()["score"]
    assert shown["board"].json()["rows"][0]["score"] == seen["one"].json()["score"]
    assert shown["items"].status_code == 200
    assert shown["series"].json() == seen["series"].json()
    assert views(None)["board"].json()["hidden"] is False

    withdrawn = client.post(
        f"/api/v1/phases/{phase}/publish", params={"published": "false"}, headers=auth(organizer)
    )
    assert withdrawn.json()["published"] is False
    withdrawn_views = views(token)
    assert _hidden(withdrawn_views["one"].json())
    assert withdrawn_views["series"].status_code == 403


def test_validation_scores_are_public_at_once(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    token = make_user("v", "V")
    phase = competition[("chem", "validation")]
    sid = upload(client, token, phase, chem_files.ajoo).json()["id"]
    run_queue(db, settings)
    assert submission(client, token, sid)["score"] is not None
    board = client.get(f"/api/v1/phases/{phase}/leaderboard").json()
    assert board["hidden"] is False
    assert board["rows"][0]["team"] == "V"


def test_other_result_sets_are_for_organizers_only(
    client: TestClient, competition: dict[tuple[str, str], int], make_user: Callable[..., str]
) -> None:
    token = make_user("x", "X")
    phase = competition[("chem", "validation")]
    response = client.get(
        f"/api/v1/phases/{phase}/leaderboard", params={"result_set": 1}, headers=auth(token)
    )
    assert (response.status_code, response.json()["code"]) == (403, "organizer_only")
