"""Accounts: organizers create teams, users and tokens; participants read their own profile."""

from __future__ import annotations

import hashlib
from collections.abc import Callable

from fastapi.testclient import TestClient
from sqlalchemy import select
from tests_server_helpers import PROBLEM, auth

from server.db.engine import Database
from server.db.models import ApiToken


def test_organizer_creates_user_and_participant_reads_profile(
    client: TestClient, organizer: str
) -> None:
    created = client.post(
        "/api/v1/users", json={"name": "ada", "team": "Lovelace"}, headers=auth(organizer)
    )
    assert created.status_code == 201
    body = created.json()
    assert body["user"]["team"] == "Lovelace"
    assert body["user"]["role"] == "participant"
    token = body["token"]
    me = client.get("/api/v1/me", headers=auth(token))
    assert me.status_code == 200
    assert me.json()["user"]["name"] == "ada"
    assert [t["label"] for t in me.json()["tokens"]] == ["initial"]
    assert token not in me.text  # tokens are never shown again
    teams = client.get("/api/v1/teams", headers=auth(organizer)).json()
    assert [t["name"] for t in teams] == ["Lovelace"]


def test_participant_cannot_do_organizer_things(
    client: TestClient, make_user: Callable[..., str]
) -> None:
    token = make_user("bob", "Builders")
    for method, path, body in [
        ("post", "/api/v1/users", {"name": "eve", "team": "x"}),
        ("post", "/api/v1/teams", {"name": "x"}),
        ("get", "/api/v1/users", None),
        ("get", "/api/v1/teams", None),
        ("get", "/api/v1/admin/queue", None),
        ("get", "/api/v1/admin/audit", None),
        ("post", "/api/v1/users/1/tokens", {"label": "x"}),
        ("post", "/api/v1/tokens/1/revoke", None),
    ]:
        response = client.request(method, path, json=body, headers=auth(token))
        assert response.status_code == 403, (path, response.text)
        assert response.headers["content-type"] == PROBLEM
        assert response.json()["code"] == "organizer_only"


def test_missing_bad_and_revoked_tokens_are_401_problems(
    client: TestClient, organizer: str, make_user: Callable[..., str]
) -> None:
    anonymous = client.get("/api/v1/me")
    assert anonymous.status_code == 401
    assert anonymous.headers["content-type"] == PROBLEM
    assert anonymous.json()["code"] == "unauthenticated"
    assert client.get("/api/v1/me", headers=auth("lbd_nope")).json()["code"] == "invalid_token"

    token = make_user("carol", "C")
    me = client.get("/api/v1/me", headers=auth(token)).json()
    user_id, token_id = me["user"]["id"], me["tokens"][0]["id"]
    second = client.post(
        f"/api/v1/users/{user_id}/tokens", json={"label": "laptop"}, headers=auth(organizer)
    )
    assert second.status_code == 201
    revoked = client.post(f"/api/v1/tokens/{token_id}/revoke", headers=auth(organizer))
    assert revoked.json()["revoked_at"] is not None
    assert client.get("/api/v1/me", headers=auth(token)).status_code == 401
    assert client.get("/api/v1/me", headers=auth(second.json()["token"])).status_code == 200
    listed = client.get(f"/api/v1/users/{user_id}/tokens", headers=auth(organizer)).json()
    assert [t["revoked_at"] is None for t in listed] == [False, True]
    actions = [
        e["action"] for e in client.get("/api/v1/admin/audit", headers=auth(organizer)).json()
    ]
    assert {"user.created", "token.issued", "token.revoked"} <= set(actions)


def test_duplicates_and_bad_names_are_rejected(client: TestClient, organizer: str) -> None:
    assert (
        client.post("/api/v1/teams", json={"name": "T"}, headers=auth(organizer)).status_code == 201
    )
    dup = client.post("/api/v1/teams", json={"name": "T"}, headers=auth(organizer))
    assert (dup.status_code, dup.json()["code"]) == (409, "team_exists")
    no_team = client.post("/api/v1/users", json={"name": "solo"}, headers=auth(organizer))
    assert (no_team.status_code, no_team.json()["code"]) == (409, "team_required")
    bad = client.post(
        "/api/v1/users", json={"name": "<script>", "team": "T"}, headers=auth(organizer)
    )
    assert bad.status_code == 422
    assert bad.json()["code"] == "request_invalid"
    assert bad.json()["errors"][0]["loc"][-1] == "name"
    org = client.post(
        "/api/v1/users", json={"name": "org2", "role": "organizer"}, headers=auth(organizer)
    )
    assert org.status_code == 201
    assert client.get("/api/v1/users", headers=auth(org.json()["token"])).status_code == 200


def test_tokens_are_stored_only_as_their_sha256(
    client: TestClient, db: Database, make_user: Callable[..., str]
) -> None:
    token = make_user("hash", "H")
    with db.read() as session:
        rows = session.execute(select(ApiToken.token_hash, ApiToken.prefix)).all()
        dump = "\n".join(
            str(value) for row in session.execute(select(ApiToken.__table__)).all() for value in row
        )
    assert hashlib.sha256(token.encode()).hexdigest() in [h for h, _ in rows]
    assert token not in dump  # nothing in the table lets anyone use the token
    assert any(token.startswith(p) and len(p) < 16 for _, p in rows)
