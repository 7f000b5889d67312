"""Every endpoint and role: each operation of the OpenAPI document is public, for any signed-in
user, or for organizers only, and the API enforces exactly that (anonymous callers get 401,
participants get 403 on organizer operations). Every organizer action lands in the audit log
under the organizer's name."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pytest
from conftest import ChemFiles, run_queue, upload
from fastapi.testclient import TestClient
from tests_server_helpers import ORGANIZER, PROBLEM, PUBLIC, SIGNED_IN, api_operations, auth

from sandbox.verdicts import Verdict
from server.db.engine import Database
from server.evaluation.job import EvaluationJob
from server.evaluation.outcome import Outcome
from server.settings import Settings
from simulators.bundle import default_bundle_path

#: a valid JSON body per operation that takes one (so only the caller's role can be refused)
BODIES: dict[tuple[str, str], dict[str, Any]] = {
    # the bundle already hosted: adding it again is the organizer's no-op (200)
    ("post", "/api/v1/competitions"): {"bundle": str(default_bundle_path().resolve())},
    ("post", "/api/v1/teams"): {"name": "NewTeam"},
    ("post", "/api/v1/users"): {"name": "newbie", "team": "NewTeam"},
    ("post", "/api/v1/users/{user_id}/tokens"): {"label": "x"},
    ("patch", "/api/v1/phases/{phase_id}"): {"quota": 99},
    ("post", "/api/v1/submissions/{submission_id}/cancel"): {"refund": True},
    ("post", "/api/v1/submissions/{submission_id}/disqualify"): {"reason": "r"},
    ("post", "/api/v1/phases/{phase_id}/quota-grants"): {"team": "P", "extra": 1},
    ("post", "/api/v1/phases/{phase_id}/reruns"): {},
}


def test_every_operation_has_exactly_one_audience(client: TestClient) -> None:
    assert len(PUBLIC) + len(SIGNED_IN) + len(ORGANIZER) == len(PUBLIC | SIGNED_IN | ORGANIZER)
    operations = api_operations(client.get("/openapi.json").json())
    assert operations == PUBLIC | SIGNED_IN | ORGANIZER  # a new endpoint must be placed


@dataclass
class Caller:
    """Calls one operation with real ids (a participant's own queued submission, the phase's
    official result set) as the given token, or anonymously (None)."""

    client: TestClient
    participant: str
    values: dict[str, Any]
    upload: bytes

    def __call__(self, op: tuple[str, str], who: str | None) -> Any:
        method, template = op
        kwargs: dict[str, Any] = {"headers": auth(who) if who else {}}
        if op == ("post", "/api/v1/phases/{phase_id}/submissions"):
            kwargs["files"] = {"file": ("s.csv", self.upload, "text/csv")}
        elif op in BODIES:
            kwargs["json"] = BODIES[op]
        return self.client.request(method, template.format(**self.values), **kwargs)


@pytest.fixture
def call(
    client: TestClient,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
    organizer: str,
) -> Caller:
    token = make_user("p", "P")
    phase = competition[("chem", "validation")]
    sid = upload(client, token, phase, chem_files.ajoo).json()["id"]
    me = client.get("/api/v1/me", headers=auth(token)).json()
    [result_set] = client.get(f"/api/v1/phases/{phase}/result-sets", headers=auth(organizer)).json()
    values = {
        "slug": "lbd2021",
        "track": "chem",
        "phase": "validation",
        "name": "submission_template.csv",
        "phase_id": phase,
        "submission_id": sid,
        "item": "x",
        "user_id": me["user"]["id"],
        "token_id": me["tokens"][0]["id"],
        "result_set_id": result_set["id"],
    }
    return Caller(client, token, values, chem_files.ajoo)


def test_organizer_operations_refuse_anonymous_callers_and_participants(call: Caller) -> None:
    for op in sorted(ORGANIZER):
        anonymous = call(op, None)
        assert (anonymous.status_code, anonymous.headers["content-type"]) == (401, PROBLEM), op
        assert anonymous.json()["code"] == "unauthenticated", op
        refused = call(op, call.participant)
        assert (refused.status_code, refused.headers["content-type"]) == (403, PROBLEM), op
        assert refused.json()["code"] == "organizer_only", op


def test_signed_in_operations_refuse_anonymous_callers_and_serve_participants(
    call: Caller,
) -> None:
    for op in sorted(SIGNED_IN):
        anonymous = call(op, None)
        assert (anonymous.status_code, anonymous.headers["content-type"]) == (401, PROBLEM), op
        assert anonymous.json()["code"] == "unauthenticated", op
        served = call(op, call.participant)
        if op[1].endswith("/series"):  # a queued submission has no plot data yet
            assert (served.status_code, served.json()["code"]) == (404, "series_not_found")
        else:
            assert served.status_code in (200, 201), (op, served.text)


def test_public_operations_serve_anonymous_callers(call: Caller) -> None:
    for op in sorted(PUBLIC):
        response = call(op, None)
        assert response.status_code == 200, (op, response.text)


def _scored(job: EvaluationJob, progress: Any, should_stop: Any) -> Outcome:
    return Outcome(verdict=Verdict.SCORED, score=0.5)


def test_every_organizer_action_is_in_the_audit_log(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    org = auth(organizer)
    me = client.get("/api/v1/me", headers=org).json()["user"]
    start = client.get("/api/v1/admin/audit", params={"limit": 1}, headers=org).json()[0]["id"]
    phase = competition[("chem", "validation")]
    token = make_user("p", "P")
    user = client.get("/api/v1/me", headers=auth(token)).json()["user"]
    keep = upload(client, token, phase, chem_files.ajoo).json()["id"]
    drop = upload(client, token, phase, chem_files.ajoo).json()["id"]

    def ok(response: Any) -> Any:
        assert response.status_code in (200, 201), response.text
        return response.json()

    ok(client.post("/api/v1/teams", json={"name": "Other"}, headers=org))
    second = ok(client.post(f"/api/v1/users/{user['id']}/tokens", json={"label": "l"}, headers=org))
    ok(client.post(f"/api/v1/tokens/{second['info']['id']}/revoke", headers=org))
    ok(client.patch(f"/api/v1/phases/{phase}", json={"quota": 50}, headers=org))
    grant = {"team": "P", "extra": 2}
    ok(client.post(f"/api/v1/phases/{phase}/quota-grants", json=grant, headers=org))
    ok(client.post(f"/api/v1/submissions/{drop}/cancel", json={"refund": True}, headers=org))
    run_queue(db, settings, evaluate=_scored)
    ok(client.post(f"/api/v1/submissions/{keep}/disqualify", json={"reason": "r"}, headers=org))
    rerun = ok(client.post(f"/api/v1/phases/{phase}/reruns", json={}, headers=org))
    run_queue(db, settings, evaluate=_scored)
    ok(client.post(f"/api/v1/result-sets/{rerun['id']}/promote", headers=org))
    ok(client.post(f"/api/v1/phases/{phase}/publish", headers=org))
    ok(client.post(f"/api/v1/phases/{phase}/publish", params={"published": "false"}, headers=org))

    events = [
        e
        for e in client.get("/api/v1/admin/audit", params={"limit": 1000}, headers=org).json()
        if e["id"] > start
    ]
    mine = f"user:{me['id']}:"
    by_organizer = [e["action"] for e in reversed(events) if e["actor"].startswith(mine)]
    assert by_organizer == [
        "team.created",  # make_user's team ...
        "user.created",
        "token.issued",  # ... and the user's first token
        "team.created",
        "token.issued",
        "token.revoked",
        "phase.updated",
        "quota.granted",
        "submission.cancelled",
        "submission.disqualified",
        "result_set.rerun",
        "result_set.promoted",
        "phase.published",
        "phase.unpublished",
    ]
