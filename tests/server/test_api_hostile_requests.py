"""Requests the audit found to be 500s, and upload file names that broke things or misled
(issue 12 items 7 and 8): each must be a 4xx problem, or be handled, on SQLite and PostgreSQL.

* integer ids above int64 in any path, query or body, anonymous or not;
* ``PATCH /api/v1/phases/{id}`` with explicit nulls or naive datetimes;
* NUL in a path, a query, a JSON string, an upload's file name;
* control characters and bidi overrides in file names, neutralised wherever shown;
* a ROBO zip uploaded as ``..`` (and ``.``, empty, slashes): accepted and run, never
  ``platform_error``, never a path of the worker's in what the participant sees.
"""

from __future__ import annotations

import io
import re
import zipfile
from collections.abc import Callable
from typing import Any

import pytest
from conftest import run_queue
from fastapi.testclient import TestClient
from sqlalchemy import update
from tests_server_helpers import PROBLEM, auth

from server.cli.submissions import describe_submission
from server.db.engine import Database
from server.db.models import Submission
from server.settings import Settings

AJOO_PATH = "bundles/lbd2021/chem/prize_winners/1_Ajoo/submission.csv"
HUGE = [2**63, 2**64 + 5, 10**30]


def _is_problem(response: Any, *statuses: int) -> None:
    assert response.status_code in statuses, (response.status_code, response.text[:300])
    assert response.headers["content-type"].startswith(PROBLEM), response.headers


def _operations(client: TestClient) -> list[tuple[str, str, dict[str, Any]]]:
    spec = client.get("/openapi.json").json()
    return [
        (method, path, op)
        for path, item in spec["paths"].items()
        for method, op in item.items()
        if path.startswith("/api/")
    ]


def _fill(path: str, op: dict[str, Any], value: str) -> str:
    """``path`` with every integer parameter set to ``value`` and strings to plain names."""
    for param in op.get("parameters", []):
        if param["in"] != "path":
            continue
        is_int = param["schema"].get("type") == "integer"
        path = path.replace("{" + param["name"] + "}", value if is_int else "validation")
    return path


def _call(client: TestClient, method: str, path: str, headers: dict[str, str]) -> Any:
    body = {} if method in ("post", "patch") else None
    return client.request(method.upper(), path, json=body, headers=headers)


def test_ids_above_int64_are_problems_on_every_route(
    client: TestClient, organizer: str, make_user: Callable[..., str]
) -> None:
    participant = make_user("alice", "ajoo")
    tried = 0
    for method, template, op in _operations(client):
        if not any(
            p["in"] == "path" and p["schema"].get("type") == "integer"
            for p in op.get("parameters", [])
        ):
            continue
        for value in HUGE:
            path = _fill(template, op, str(value))
            for headers in ({}, auth(participant), auth(organizer)):
                response = _call(client, method, path, headers)
                assert response.status_code < 500, (method, path, response.text[:300])
                _is_problem(response, 401, 403, 404, 405, 422)
                tried += 1
    assert tried > 100


def test_ids_above_int64_are_not_server_errors_on_pages(
    client: TestClient, organizer: str, make_user: Callable[..., str]
) -> None:
    participant = make_user("alice", "ajoo")
    for value in HUGE:
        for path in (
            f"/submissions/{value}",
            f"/submissions/{value}/progress.json",
            f"/submissions/{value}/plots/system_01",
            f"/c/lbd2021/organizer/tracks/chem/phases/final/result-sets?from={value}&to={value}",
        ):
            for token in (None, participant, organizer):
                if token is not None:
                    client.post("/sign-in", data={"token": token})
                else:
                    client.cookies.clear()
                response = client.get(path, follow_redirects=False)
                assert response.status_code < 500, (path, response.text[:300])
                assert response.status_code != 200, path


def test_ids_above_int64_in_queries_and_bodies_are_problems(
    client: TestClient, organizer: str, competition: dict[tuple[str, str], int]
) -> None:
    phase = competition[("chem", "validation")]
    org = auth(organizer)
    for value in HUGE:
        for path in (
            f"/api/v1/phases/{phase}/submissions?offset={value}",
            f"/api/v1/phases/{phase}/leaderboard?result_set={value}",
            f"/api/v1/admin/audit?before_id={value}",
        ):
            _is_problem(client.get(path, headers=org), 422)
        _is_problem(client.get(f"/api/v1/phases/{phase}/leaderboard?result_set={value}"), 422)
        rerun = client.post(
            f"/api/v1/phases/{phase}/reruns", json={"submissions": [value]}, headers=org
        )
        _is_problem(rerun, 422)
        _is_problem(
            client.patch(f"/api/v1/phases/{phase}", json={"quota": value}, headers=org), 422
        )


@pytest.mark.parametrize("field", ["title", "visibility", "counting_rule", "budgets", "limits"])
def test_patch_phase_with_an_explicit_null_is_a_problem(
    client: TestClient, organizer: str, competition: dict[tuple[str, str], int], field: str
) -> None:
    phase = competition[("robo", "validation")]
    response = client.patch(f"/api/v1/phases/{phase}", json={field: None}, headers=auth(organizer))
    _is_problem(response, 422)
    assert field in response.json()["detail"]
    assert client.get(f"/api/v1/phases/{phase}").json()[field] is not None  # nothing changed


def test_patch_phase_nulls_that_mean_something_are_accepted(
    client: TestClient, organizer: str, competition: dict[tuple[str, str], int]
) -> None:
    phase = competition[("chem", "validation")]
    org = auth(organizer)
    set_window = {"opens_at": "2026-01-01T00:00:00Z", "closes_at": "2099-01-01T00:00:00+02:00"}
    assert client.patch(f"/api/v1/phases/{phase}", json=set_window, headers=org).status_code == 200
    cleared = client.patch(
        f"/api/v1/phases/{phase}",
        json={"opens_at": None, "closes_at": None, "quota": None},
        headers=org,
    )
    assert cleared.status_code == 200, cleared.text
    got = cleared.json()
    assert (got["opens_at"], got["closes_at"], got["quota"]) == (None, None, None)


@pytest.mark.parametrize(
    "body",
    [
        {"opens_at": "2026-01-01T00:00:00"},
        {"opens_at": "2026-01-01T00:00:00", "closes_at": "2099-01-01T00:00:00Z"},
        {"opens_at": "2026-01-01T00:00:00+01:00", "closes_at": "2099-01-01T00:00:00"},
    ],
)
def test_patch_phase_with_a_naive_datetime_is_a_problem(
    client: TestClient, organizer: str, competition: dict[tuple[str, str], int], body: Any
) -> None:
    phase = competition[("chem", "validation")]
    response = client.patch(f"/api/v1/phases/{phase}", json=body, headers=auth(organizer))
    _is_problem(response, 422)
    assert "timezone" in response.json()["detail"]


def test_nul_in_paths_queries_and_json_strings_is_a_problem(
    client: TestClient, organizer: str, competition: dict[tuple[str, str], int]
) -> None:
    org = auth(organizer)
    phase = competition[("chem", "validation")]
    _is_problem(client.get("/api/v1/competitions/lbd%002021"), 404)
    _is_problem(client.get("/api/v1/competitions/lbd2021/tracks/chem/downloads/a%00b"), 404)
    _is_problem(client.get(f"/api/v1/phases/{phase}/submissions?team=a%00b", headers=org), 422)
    _is_problem(client.post("/api/v1/users", json={"name": "x", "team": "a\0b"}, headers=org), 422)
    _is_problem(client.post("/api/v1/users/1/tokens", json={"label": "a\0b"}, headers=org), 422)
    _is_problem(
        client.post(f"/api/v1/phases/{phase}/reruns", json={"note": "a\0b"}, headers=org), 422
    )
    _is_problem(
        client.post(
            f"/api/v1/phases/{phase}/quota-grants", json={"team": "a\0b", "extra": 1}, headers=org
        ),
        422,
    )
    _is_problem(client.patch(f"/api/v1/phases/{phase}", json={"title": "a\0b"}, headers=org), 422)


def _raw_upload(client: TestClient, token: str, phase: int, filename: bytes, data: bytes) -> Any:
    """A multipart upload whose file name bytes are exactly ``filename`` (clients escape)."""
    boundary = "hostilenameboundary"
    body = (
        f"--{boundary}\r\n".encode()
        + b'Content-Disposition: form-data; name="file"; filename="'
        + filename
        + b'"\r\nContent-Type: application/octet-stream\r\n\r\n'
        + data
        + f"\r\n--{boundary}--\r\n".encode()
    )
    return client.post(
        f"/api/v1/phases/{phase}/submissions",
        content=body,
        headers={**auth(token), "Content-Type": f"multipart/form-data; boundary={boundary}"},
    )


UNSHOWN = re.compile(
    "[\x00-\x08\x0b-\x0c\x0e-\x1f\x7f-\x9f\u200b-\u200f\u202a-\u202e\u2066-\u2069]"
)


def _unshown(text: str) -> list[str]:
    """Control and bidi characters in ``text`` other than line ends and tabs."""
    return UNSHOWN.findall(text)


@pytest.mark.parametrize(
    ("sent", "stored"),
    [
        (b"a\x00b.csv", "a?b.csv"),
        ("\u202egpj.csv".encode(), "?gpj.csv"),
        (b"\x1b[2J\x1b[32mscore 0.0\x07.csv", "?[2J?[32mscore 0.0?.csv"),
        ("x\u2066y\u200b.csv".encode(), "x?y?.csv"),
        ("é".encode() * 200, "é" * 127),  # at most 255 bytes, cut at a character
    ],
)
def test_upload_file_names_are_stored_and_shown_neutralised(
    client: TestClient,
    make_user: Callable[..., str],
    competition: dict[tuple[str, str], int],
    sent: bytes,
    stored: str,
) -> None:
    token = make_user("alice", "ajoo")
    with open(AJOO_PATH, "rb") as fh:
        data = fh.read()
    response = _raw_upload(client, token, competition[("chem", "validation")], sent, data)
    assert response.status_code == 201, response.text
    assert response.json()["filename"] == stored
    again = client.get(f"/api/v1/submissions/{response.json()['id']}", headers=auth(token))
    assert again.json()["filename"] == stored
    assert client.post("/sign-in", data={"token": token}).status_code in (200, 303)
    page = client.get("/me").text
    assert stored in page
    assert not _unshown(page)


def test_names_stored_before_the_rules_are_neutralised_when_shown(
    client: TestClient,
    db: Database,
    make_user: Callable[..., str],
    competition: dict[tuple[str, str], int],
) -> None:
    token = make_user("alice", "ajoo")
    with open(AJOO_PATH, "rb") as fh:
        created = _raw_upload(
            client, token, competition[("chem", "validation")], b"a.csv", fh.read()
        )
    sid = created.json()["id"]
    legacy = "\x1b]52;c;cGF5bG9hZA==\x07\u202egpj.csv"  # a clipboard write and a bidi override
    with db.write() as session:
        session.execute(update(Submission).where(Submission.id == sid).values(filename=legacy))
    shown = client.get(f"/api/v1/submissions/{sid}", headers=auth(token)).json()
    assert shown["filename"] == "?]52;c;cGF5bG9hZA==??gpj.csv"
    assert not _unshown(describe_submission(shown))
    assert not _unshown(describe_submission({**shown, "filename": legacy}))
    client.post("/sign-in", data={"token": token})
    for page in (client.get("/me").text, client.get(f"/submissions/{sid}").text):
        assert "gpj.csv" in page
        assert not _unshown(page)


def _failing_controller_zip() -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as zf:
        zf.writestr(
            "controller.py",
            "class controller:\n"
            "    def __init__(self, system, d_control):\n"
            "        pass\n"
            "    def get_input(self, state, position, target):\n"
            "        raise RuntimeError('fails on purpose')\n",
        )
    return out.getvalue()


@pytest.mark.parametrize("name", [b"..", b".", b"", b"/", b"a/..", b"..\\..", b"../../etc/x/.."])
def test_a_robo_zip_named_dot_dot_is_run_not_a_platform_error(
    client: TestClient,
    db: Database,
    settings: Settings,
    make_user: Callable[..., str],
    competition: dict[tuple[str, str], int],
    name: bytes,
) -> None:
    from server.queue.capabilities import Capabilities

    token = make_user("alice", "ajoo")
    response = _raw_upload(
        client, token, competition[("robo", "validation")], name, _failing_controller_zip()
    )
    assert response.status_code == 201, response.text
    assert response.json()["filename"] == "upload"
    results = run_queue(db, settings, capabilities=Capabilities("local", "tests: trusted"))
    assert [str(r) for r in results] == ["recorded"]
    got = client.get(f"/api/v1/submissions/{response.json()['id']}", headers=auth(token)).json()
    assert got["verdict"] == "runtime_error", got
    assert "fails on purpose" in got["log_tail"]
    assert "/tmp" not in (got["message"] or "")


def test_a_legacy_dot_dot_name_still_runs(
    client: TestClient,
    db: Database,
    settings: Settings,
    make_user: Callable[..., str],
    competition: dict[tuple[str, str], int],
) -> None:
    """A row stored before the rules (named ``..``) runs under a name of the worker's own."""
    from server.queue.capabilities import Capabilities

    token = make_user("alice", "ajoo")
    response = _raw_upload(
        client, token, competition[("robo", "validation")], b"c.zip", _failing_controller_zip()
    )
    sid = response.json()["id"]
    with db.write() as session:
        session.execute(update(Submission).where(Submission.id == sid).values(filename=".."))
    results = run_queue(db, settings, capabilities=Capabilities("local", "tests: trusted"))
    assert [str(r) for r in results] == ["recorded"]
    got = client.get(f"/api/v1/submissions/{sid}", headers=auth(token)).json()
    assert got["verdict"] == "runtime_error", got
    assert "/tmp" not in (got["message"] or "")
