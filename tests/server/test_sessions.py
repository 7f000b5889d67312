"""Browser sessions are server-side records, not API tokens: tied to the token that opened them
(revoked with it), expiring when idle and at an absolute age, never accepted as ``Authorization:
Bearer``, never exchanged for a new session; deactivating a user ends every token and session.
On SQLite and PostgreSQL."""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from datetime import timedelta

from conftest import ChemFiles
from fastapi.testclient import TestClient
from sqlalchemy import func, select, update
from tests_server_helpers import PROBLEM, auth

from server.db.base import utcnow
from server.db.engine import Database
from server.db.models import ApiToken, User, WebSession
from server.queue.janitor_loop import JanitorLoop
from server.settings import Settings
from server.web.session import COOKIE, csrf_token
from tests.support.dispatch import RecordingDispatcher


def browser(client: TestClient, token: str | None = None) -> TestClient:
    """A browser of its own (its own cookie jar), signed in with ``token`` when given."""
    b = TestClient(client.app, follow_redirects=False)
    if token is not None:
        response = b.post("/sign-in", data={"token": token, "next": "/me"})
        assert response.status_code == 303, response.text
        assert COOKIE in b.cookies
    return b


def signed_in(b: TestClient) -> bool:
    """Whether the browser's cookie still opens /me (a signed-out browser is sent to sign in)."""
    response = b.get("/me")
    assert response.status_code in (200, 303), response.text
    return response.status_code == 200


def user_id(client: TestClient, organizer: str, name: str) -> int:
    users = client.get("/api/v1/users", headers=auth(organizer)).json()
    return int(next(u["id"] for u in users if u["name"] == name))


def test_a_session_cookie_is_not_an_api_token_and_mints_nothing(
    client: TestClient,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    token = make_user("alice", "Alice")
    b = browser(client, token)
    cookie = b.cookies[COOKIE]
    assert cookie != token
    assert signed_in(b)

    me = client.get("/api/v1/me", headers=auth(cookie))
    assert me.status_code == 401
    assert me.headers["content-type"] == PROBLEM
    assert me.json()["code"] == "invalid_token"
    phase = competition[("chem", "validation")]
    uploaded = client.post(
        f"/api/v1/phases/{phase}/submissions",
        files={"file": ("s.csv", chem_files.ajoo, "text/csv")},
        headers=auth(cookie),
    )
    assert uploaded.status_code == 401
    # pasting the cookie into the sign-in form opens nothing either
    other = browser(client)
    refused = other.post("/sign-in", data={"token": cookie})
    assert refused.status_code == 401
    assert COOKIE not in other.cookies
    # and the user's tokens are only the one the organizer issued: signing in minted none
    tokens = client.get("/api/v1/me", headers=auth(token)).json()["tokens"]
    assert [t["label"] for t in tokens] == ["initial"]


def test_revoking_a_token_ends_the_sessions_it_opened_and_only_those(
    client: TestClient, organizer: str, make_user: Callable[..., str]
) -> None:
    first = make_user("bob", "Bob")
    uid = user_id(client, organizer, "bob")
    issued = client.post(
        f"/api/v1/users/{uid}/tokens", json={"label": "laptop"}, headers=auth(organizer)
    ).json()
    second, second_id = issued["token"], issued["info"]["id"]
    by_first, by_second, again_second = (
        browser(client, first),
        browser(client, second),
        browser(client, second),
    )
    assert all(signed_in(b) for b in (by_first, by_second, again_second))

    revoked = client.post(f"/api/v1/tokens/{second_id}/revoke", headers=auth(organizer))
    assert revoked.status_code == 200
    assert not signed_in(by_second)
    assert not signed_in(again_second)
    assert signed_in(by_first)
    # a form posted with the ended session is refused, not acted on
    assert browser(client).post("/sign-in", data={"token": second}).status_code == 401


def test_sessions_expire_when_idle_and_at_their_absolute_age(
    client: TestClient, db: Database, settings: Settings, make_user: Callable[..., str]
) -> None:
    token = make_user("carol", "Carol")
    idle, absolute = settings.session_idle_seconds, settings.session_absolute_seconds
    assert 0 < idle < absolute

    b = browser(client, token)
    assert signed_in(b)
    # used a moment before the idle limit: still signed in, and the use renews it
    with db.write() as session:
        session.execute(
            update(WebSession).values(last_seen_at=utcnow() - timedelta(seconds=idle - 30))
        )
    assert signed_in(b)
    with db.read() as session:
        [row] = session.query(WebSession).all()
        assert utcnow() - row.last_seen_at < timedelta(seconds=30)
    # not used for longer than the idle limit: ended
    with db.write() as session:
        session.execute(
            update(WebSession).values(last_seen_at=utcnow() - timedelta(seconds=idle + 1))
        )
    assert not signed_in(b)

    # in use all along, but older than the absolute limit: ended too
    c = browser(client, token)
    with db.write() as session:
        session.execute(
            update(WebSession)
            .where(WebSession.ended_at.is_(None))
            .values(created_at=utcnow() - timedelta(seconds=absolute + 1), last_seen_at=utcnow())
        )
    assert not signed_in(c)
    # the cookie the browser got is no older than the absolute limit either
    d = browser(client, token)
    set_cookie = d.post("/sign-in", data={"token": token}).headers["set-cookie"]
    match = re.search(r"Max-Age=(\d+)", set_cookie, re.IGNORECASE)
    assert match is not None
    assert int(match.group(1)) == int(absolute)


def test_deactivating_a_user_ends_every_token_and_session(
    client: TestClient, db: Database, organizer: str, make_user: Callable[..., str]
) -> None:
    token = make_user("dave", "Dave")
    uid = user_id(client, organizer, "dave")
    extra = client.post(
        f"/api/v1/users/{uid}/tokens", json={"label": "ci"}, headers=auth(organizer)
    ).json()["token"]
    b = browser(client, token)
    assert signed_in(b)
    keep = make_user("erin", "Erin")  # someone else, unaffected

    assert client.post(f"/api/v1/users/{uid}/deactivate", headers=auth(token)).status_code == 403
    done = client.post(f"/api/v1/users/{uid}/deactivate", headers=auth(organizer))
    assert done.status_code == 200, done.text
    assert done.json()["active"] is False

    for t in (token, extra):
        response = client.get("/api/v1/me", headers=auth(t))
        assert response.status_code == 401
        assert response.json()["code"] == "invalid_token"
    assert not signed_in(b)
    refused = browser(client).post("/sign-in", data={"token": token})
    assert refused.status_code == 401
    assert "deactivated" in refused.text
    listed = client.get(f"/api/v1/users/{uid}/tokens", headers=auth(organizer)).json()
    assert all(t["revoked_at"] is not None for t in listed)
    again = client.post(f"/api/v1/users/{uid}/tokens", json={}, headers=auth(organizer))
    assert again.status_code == 409
    assert again.json()["code"] == "user_inactive"
    assert client.get("/api/v1/me", headers=auth(keep)).status_code == 200
    audit = client.get(
        "/api/v1/admin/audit", params={"action": "user.deactivated"}, headers=auth(organizer)
    ).json()
    assert [e["subject"] for e in audit] == [f"user:{uid}"]
    assert audit[0]["details"]["tokens_revoked"] == 2
    assert audit[0]["details"]["sessions_ended"] == 1
    # an organizer cannot lock themselves out this way
    me = client.get("/api/v1/me", headers=auth(organizer)).json()["user"]["id"]
    own = client.post(f"/api/v1/users/{me}/deactivate", headers=auth(organizer))
    assert own.status_code == 409
    assert own.json()["code"] == "cannot_deactivate_self"
    # activating again lets the user in with a new token only: the old ones stay revoked
    back = client.post(f"/api/v1/users/{uid}/activate", headers=auth(organizer))
    assert back.status_code == 200
    assert back.json()["active"] is True
    assert client.get("/api/v1/me", headers=auth(token)).status_code == 401
    fresh = client.post(f"/api/v1/users/{uid}/tokens", json={}, headers=auth(organizer))
    assert fresh.status_code == 201
    assert client.get("/api/v1/me", headers=auth(fresh.json()["token"])).status_code == 200
    assert not signed_in(b)


def newest_session(db: Database) -> int:
    with db.read() as session:
        found = session.scalar(select(func.max(WebSession.id)))
    assert found is not None
    return int(found)


def test_the_janitor_deletes_sessions_that_can_no_longer_be_used(
    client: TestClient,
    db: Database,
    settings: Settings,
    organizer: str,
    make_user: Callable[..., str],
) -> None:
    fay, gil, hal = make_user("fay", "Fay"), make_user("gil", "Gil"), make_user("hal", "Hal")
    gil_id, hal_id = user_id(client, organizer, "gil"), user_id(client, organizer, "hal")

    def token_of_gil() -> tuple[str, int]:
        issued = client.post(f"/api/v1/users/{gil_id}/tokens", json={}, headers=auth(organizer))
        return issued.json()["token"], issued.json()["info"]["id"]

    live = browser(client, fay)
    kept = [newest_session(db)]
    signed_out = browser(client, gil)
    cookie = signed_out.cookies[COOKIE]
    assert signed_out.post("/sign-out", data={"csrf": csrf_token(cookie)}).status_code == 303
    browser(client, gil)
    idle = newest_session(db)
    browser(client, gil)
    old = newest_session(db)
    with db.write() as session:
        session.execute(
            update(WebSession)
            .where(WebSession.id == idle)
            .values(last_seen_at=utcnow() - timedelta(seconds=settings.session_idle_seconds))
        )
        session.execute(
            update(WebSession)
            .where(WebSession.id == old)
            .values(created_at=utcnow() - timedelta(seconds=settings.session_absolute_seconds))
        )
    revoked, revoked_id = token_of_gil()
    browser(client, revoked)
    quietly, quietly_id = token_of_gil()
    browser(client, quietly)
    browser(client, hal)
    assert client.post(f"/api/v1/tokens/{revoked_id}/revoke", headers=auth(organizer))
    with db.write() as session:  # revoked, deactivated by paths that did not end the sessions
        session.execute(
            update(ApiToken).where(ApiToken.id == quietly_id).values(revoked_at=utcnow())
        )
        session.execute(update(User).where(User.id == hal_id).values(active=False))
    still = browser(client, gil)
    kept.append(newest_session(db))
    with db.read() as session:
        assert session.scalar(select(func.count(WebSession.id))) == 8

    loop = JanitorLoop(settings, db, RecordingDispatcher())
    assert loop.prune_sessions() == 6
    with db.read() as session:
        assert list(session.scalars(select(WebSession.id).order_by(WebSession.id))) == kept
    assert signed_in(live)
    assert signed_in(still)
    assert loop.prune_sessions() == 0

    # the janitor's own thread does it at its first sweep
    browser(client, gil).post("/sign-out", data={"csrf": "wrong"})  # refused: stays open
    ended = browser(client, gil)
    ended.post("/sign-out", data={"csrf": csrf_token(ended.cookies[COOKIE])})
    loop.start()
    try:
        with db.read() as session:
            count = select(func.count(WebSession.id))
            for _ in range(100):
                if session.scalar(count) == 3:
                    break
                session.rollback()
                time.sleep(0.1)
            assert session.scalar(count) == 3
    finally:
        loop.stop()
