"""Uploading and reading submissions: the accept path, validation, quota, access, organizer actions.

Scores are computed by a real worker (the CHEM evaluator) and compared with ACCEPTANCE.md.
"""

from __future__ import annotations

import io
import stat
import zipfile
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from conftest import ChemFiles, accepted, run_queue, submission, upload
from fastapi.testclient import TestClient
from sqlalchemy import select
from tests_server_helpers import PROBLEM, auth

from server.db.engine import Database
from server.db.models import StoredBlob
from server.settings import Settings
from tests.support.dispatch import RecordingDispatcher

# ACCEPTANCE.md, CHEM: Ajoo's validation score (6 decimals printed) and per-system figures (4)
AJOO_VALIDATION = 0.084143
AJOO_FINAL = 0.08900573360205216
AJOO_SYSTEMS = {"system_01": 0.1303, "system_03": 0.1180, "system_05": 0.0622}


def blobs(settings: Settings) -> list[Path]:
    """Files in the local blob cache (written by workers, never by the API)."""
    root = settings.data_dir / "blobs"
    return [p for p in root.rglob("*") if p.is_file()] if root.exists() else []


def stored_blobs(db: Database) -> list[str]:
    """Submission bytes in the database (the source of truth), by sha256."""
    with db.read() as session:
        return list(session.scalars(select(StoredBlob.sha256).order_by(StoredBlob.sha256)))


def test_ajoo_upload_is_queued_evaluated_and_reported(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    dispatcher: RecordingDispatcher,
    chem_files: ChemFiles,
) -> None:
    token = make_user("ajoo", "Ajoo")
    phase = competition[("chem", "validation")]
    sub = accepted(client, token, phase, chem_files.ajoo)
    assert (sub["state"], sub["verdict"], sub["score"]) == ("queued", None, None)
    assert sub["charged"] is True
    assert len(dispatcher.dispatched) == 1  # dispatched once, after the commit
    assert dispatcher.tracks == ["chem"]
    assert stored_blobs(db) == [sub["sha256"]]  # the bytes are in the database ...
    assert blobs(settings) == []  # ... and the API wrote no file

    assert [str(r) for r in run_queue(db, settings)] == ["recorded"]
    assert [p.name for p in blobs(settings)] == [sub["sha256"]]  # the worker's cached copy
    got = submission(client, token, sub["id"])
    assert (got["state"], got["verdict"]) == ("done", "scored")
    assert got["score"] == pytest.approx(AJOO_VALIDATION, abs=5e-7)
    assert got["progress"] == {"done": 300, "total": 300}
    systems = {s["system"]: s["score"] for s in got["systems"]}
    assert len(systems) == 6
    for name, printed in AJOO_SYSTEMS.items():
        assert round(systems[name], 4) == printed
    provenance = got["provenance"]
    assert provenance["submission_sha256"] == sub["sha256"]
    assert provenance["evaluator_version"].startswith("chem/")
    assert provenance["bundle_checksum"]
    assert provenance["worker_id"] == "test-worker"
    assert provenance["timings"]["seconds"] > 0
    assert got["scores_hidden"] is False

    items = client.get(f"/api/v1/submissions/{sub['id']}/items", headers=auth(token)).json()
    assert len(items) == 300
    assert all(i["has_series"] for i in items)
    first = items[0]
    assert first["score"] == pytest.approx(
        first["terms"]["j_dev"] + first["terms"]["j_ctrl"], rel=1e-15
    )
    series = client.get(
        f"/api/v1/submissions/{sub['id']}/items/{first['item']}/series", headers=auth(token)
    ).json()
    assert len(series["arrays"]["y"]) == 1901


def test_final_phase_score_reproduces_acceptance(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    token = make_user("ajoo", "Ajoo")
    sub = upload(client, token, competition[("chem", "final")], chem_files.ajoo).json()
    run_queue(db, settings)
    got = submission(client, organizer, sub["id"])
    assert got["verdict"] == "scored"
    assert abs(got["score"] - AJOO_FINAL) < 1e-9


@pytest.mark.parametrize(
    ("data", "filename", "rule"),
    [
        (b"ID,U1\nx,1\n", "bad.csv", "chem.missing_columns"),
        (b"", "empty.csv", "empty_upload"),
        (b"\xff\xfe\x00garbage", "bin.csv", None),
    ],
)
def test_bad_upload_is_a_problem_and_costs_nothing(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    dispatcher: RecordingDispatcher,
    data: bytes,
    filename: str,
    rule: str | None,
) -> None:
    token = make_user("ann", "A")
    phase = competition[("chem", "validation")]
    response = upload(client, token, phase, data, filename)
    assert response.status_code == 422, response.text
    assert response.headers["content-type"] == PROBLEM
    problem = response.json()
    if rule is not None:
        assert problem["code"] == rule
    assert problem["code"] != "request_invalid"
    assert problem["detail"]
    assert problem["location"].get("file") == filename
    assert client.get(f"/api/v1/phases/{phase}", headers=auth(token)).json()["quota_used"] == 0
    listed = client.get(f"/api/v1/phases/{phase}/submissions", headers=auth(token)).json()
    assert listed["total"] == 0
    assert stored_blobs(db) == []
    assert blobs(settings) == []
    assert dispatcher.dispatched == []


def _zip(entries: list[tuple[zipfile.ZipInfo | str, bytes]]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        for info, data in entries:
            zf.writestr(info, data)
    return buffer.getvalue()


def _symlink(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name)
    info.create_system = 3
    info.external_attr = (stat.S_IFLNK | 0o777) << 16
    return info


CONTROLLER = b"class controller:\n    pass\n"


@pytest.mark.parametrize(
    ("data", "rule", "place"),
    [
        (
            _zip([("controller.py", CONTROLLER), ("../evil.py", b"x")]),
            "path_traversal",
            "../evil.py",
        ),
        (_zip([("controller.py", CONTROLLER), ("/etc/evil", b"x")]), "absolute_path", "/etc/evil"),
        (
            _zip([("controller.py", CONTROLLER), (_symlink("link"), b"/etc/passwd")]),
            "symlink",
            "link",
        ),
        (_zip([("notes.txt", b"hello")]), "no_entry_point", "robo.zip"),
        (b"PK\x03\x04 this is not really a zip", "not_a_zip", "robo.zip"),
    ],
    ids=["dotdot", "absolute", "symlink", "no-entry-point", "not-a-zip"],
)
def test_a_hostile_robo_zip_is_a_problem_naming_rule_and_file_and_costs_nothing(
    client: TestClient,
    db: Database,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    dispatcher: RecordingDispatcher,
    data: bytes,
    rule: str,
    place: str,
) -> None:
    token = make_user("rob", "Robots")
    phase = competition[("robo", "validation")]
    response = upload(client, token, phase, data, "robo.zip")
    assert (response.status_code, response.headers["content-type"]) == (422, PROBLEM)
    problem = response.json()
    assert (problem["code"], problem["location"].get("file")) == (rule, place), problem
    assert problem["detail"]
    assert client.get(f"/api/v1/phases/{phase}", headers=auth(token)).json()["quota_used"] == 0
    assert (
        client.get(f"/api/v1/phases/{phase}/submissions", headers=auth(token)).json()["total"] == 0
    )
    assert stored_blobs(db) == []
    assert dispatcher.dispatched == []


def test_bad_row_names_line_and_column(
    client: TestClient,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    token = make_user("ann", "A")
    lines = chem_files.ajoo.decode().splitlines()
    cells = lines[5].split(",")
    cells[-1] = "twelve"
    lines[5] = ",".join(cells)
    response = upload(client, token, competition[("chem", "validation")], "\n".join(lines).encode())
    assert response.status_code == 422
    location = response.json()["location"]
    assert (location["row"], location["column"]) == (6, "U8")


def test_quota_is_enforced_and_grants_add_uploads(
    client: TestClient,
    db: Database,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    token = make_user("q", "Quota")
    phase = competition[("chem", "validation")]
    patched = client.patch(f"/api/v1/phases/{phase}", json={"quota": 2}, headers=auth(organizer))
    assert patched.json()["quota"] == 2
    for _ in range(2):
        assert upload(client, token, phase, chem_files.ajoo).status_code == 201
    refused = upload(client, token, phase, chem_files.ajoo)
    assert refused.status_code == 429
    assert (refused.json()["code"], refused.json()["used"]) == ("quota_exceeded", 2)
    granted = client.post(
        f"/api/v1/phases/{phase}/quota-grants",
        json={"team": "Quota", "extra": 1},
        headers=auth(organizer),
    )
    assert granted.json()["remaining"] == 1
    assert upload(client, token, phase, chem_files.ajoo).status_code == 201
    assert upload(client, token, phase, chem_files.ajoo).status_code == 429
    assert client.get(f"/api/v1/phases/{phase}", headers=auth(token)).json()["quota_remaining"] == 0
    assert len(stored_blobs(db)) == 1  # three submissions of the same bytes: one blob (sha256)


def test_teams_see_only_their_own_submissions(
    client: TestClient,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    alice, bob = make_user("alice", "A"), make_user("bob", "B")
    teammate = make_user("alice2", "A")
    phase = competition[("chem", "validation")]
    sid = upload(client, alice, phase, chem_files.ajoo).json()["id"]
    hidden = client.get(f"/api/v1/submissions/{sid}", headers=auth(bob))
    assert (hidden.status_code, hidden.json()["code"]) == (404, "submission_not_found")
    for path in (f"/api/v1/submissions/{sid}/items", f"/api/v1/submissions/{sid}/items/x/series"):
        assert client.get(path, headers=auth(bob)).status_code == 404
    assert client.post(f"/api/v1/submissions/{sid}/select", headers=auth(bob)).status_code == 404
    assert client.get(f"/api/v1/submissions/{sid}", headers=auth(teammate)).status_code == 200
    assert client.get(f"/api/v1/phases/{phase}/submissions", headers=auth(bob)).json()["total"] == 0
    assert (
        client.get(f"/api/v1/phases/{phase}/submissions", headers=auth(teammate)).json()["total"]
        == 1
    )
    everyone = client.get(f"/api/v1/phases/{phase}/submissions", headers=auth(organizer)).json()
    assert everyone["total"] == 1
    assert everyone["items"][0]["evaluations"][0]["state"] == "queued"
    assert client.get(f"/api/v1/submissions/{sid}").status_code == 401


def test_size_window_and_team_rules(
    client: TestClient,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    token = make_user("w", "W")
    phase = competition[("chem", "validation")]
    client.patch(
        f"/api/v1/phases/{phase}",
        json={"limits": {"max_upload_bytes": 1000}},
        headers=auth(organizer),
    )
    big = upload(client, token, phase, chem_files.ajoo)
    assert (big.status_code, big.json()["code"]) == (413, "upload_too_large")
    client.patch(
        f"/api/v1/phases/{phase}",
        json={"limits": {"max_upload_bytes": 1 << 24}},
        headers=auth(organizer),
    )
    past = (datetime.now(UTC) - timedelta(days=2)).isoformat()
    yesterday = (datetime.now(UTC) - timedelta(days=1)).isoformat()
    client.patch(
        f"/api/v1/phases/{phase}",
        json={"opens_at": past, "closes_at": yesterday},
        headers=auth(organizer),
    )
    closed = upload(client, token, phase, chem_files.ajoo)
    assert (closed.status_code, closed.json()["code"]) == (409, "phase_closed")
    tomorrow = (datetime.now(UTC) + timedelta(days=1)).isoformat()
    later = (datetime.now(UTC) + timedelta(days=2)).isoformat()
    client.patch(
        f"/api/v1/phases/{phase}",
        json={"opens_at": tomorrow, "closes_at": later},
        headers=auth(organizer),
    )
    early = upload(client, token, phase, chem_files.ajoo)
    assert (early.status_code, early.json()["code"]) == (409, "phase_not_open")
    assert client.get(f"/api/v1/phases/{phase}").json()["is_open"] is False
    no_team = upload(client, organizer, phase, chem_files.ajoo)
    assert (no_team.status_code, no_team.json()["code"]) == (403, "no_team")
    bad_window = client.patch(
        f"/api/v1/phases/{phase}",
        json={"opens_at": later, "closes_at": tomorrow},
        headers=auth(organizer),
    )
    assert (bad_window.status_code, bad_window.json()["code"]) == (409, "phase_window_invalid")


@pytest.mark.parametrize(
    ("sent", "stored"),
    [
        ("C:\\Users\\ajoo\\submission.csv", "submission.csv"),
        ("../../etc/submission.csv", "submission.csv"),
        ("dir/", "upload"),
        ("x" * 300 + ".csv", "x" * 255),
    ],
)
def test_upload_is_stored_under_the_client_file_name_without_its_directories(
    client: TestClient,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
    sent: str,
    stored: str,
) -> None:
    token = make_user("n", "N")
    created = accepted(client, token, competition[("chem", "validation")], chem_files.ajoo, sent)
    assert created["filename"] == stored


def test_cancel_refunds_and_is_never_evaluated(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    token = make_user("c", "C")
    phase = competition[("chem", "validation")]
    sid = upload(client, token, phase, chem_files.ajoo).json()["id"]
    assert (
        client.post(f"/api/v1/submissions/{sid}/cancel", json={}, headers=auth(token)).status_code
        == 403
    )
    cancelled = client.post(
        f"/api/v1/submissions/{sid}/cancel", json={"refund": True}, headers=auth(organizer)
    )
    assert cancelled.status_code == 200
    assert (cancelled.json()["state"], cancelled.json()["charged"]) == ("cancelled", False)
    again = client.post(f"/api/v1/submissions/{sid}/cancel", json={}, headers=auth(organizer))
    assert (again.status_code, again.json()["code"]) == (409, "already_cancelled")
    assert run_queue(db, settings) == []
    assert client.get(f"/api/v1/phases/{phase}", headers=auth(token)).json()["quota_used"] == 0


def test_disqualified_submission_leaves_the_leaderboard(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    token = make_user("d", "D")
    phase = competition[("chem", "validation")]
    sid = upload(client, token, phase, chem_files.ajoo).json()["id"]
    run_queue(db, settings)
    assert [
        r["team"] for r in client.get(f"/api/v1/phases/{phase}/leaderboard").json()["rows"]
    ] == ["D"]
    dq = client.post(
        f"/api/v1/submissions/{sid}/disqualify",
        json={"reason": "shared code"},
        headers=auth(organizer),
    )
    assert dq.json()["disqualified_reason"] == "shared code"
    assert client.get(f"/api/v1/phases/{phase}/leaderboard").json()["rows"] == []
    audit = client.get(
        "/api/v1/admin/audit", params={"subject": f"submission:{sid}"}, headers=auth(organizer)
    ).json()
    assert [e["action"] for e in audit] == ["submission.disqualified", "submission.accepted"]


def test_robo_upload_says_how_it_will_run(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
) -> None:
    token = make_user("r", "R")
    phase = competition[("robo", "validation")]
    controller = (
        b"class controller:\n"
        b"    def __init__(self, system, d_control):\n"
        b"        self.p = d_control\n"
        b"    def get_input(self, state, position, target):\n"
        b"        return [0.0] * self.p\n"
    )
    first = accepted(client, token, phase, controller, "controller.py")
    assert "never runs unisolated" in first["notices"][0]
    # a CHEM-only worker leaves it queued
    assert run_queue(db, settings) == []
    assert submission(client, token, first["id"])["state"] == "queued"

    from server.queue.capabilities import Capabilities
    from server.queue.worker import Worker

    local = Worker(db, settings, Capabilities("local", "allowed"), worker_id="local-worker")
    local.register()
    second = upload(client, token, phase, controller, "controller.py")
    assert "WITHOUT isolation" in second.json()["notices"][0]
    # the notice is kept with the submission
    again = submission(client, token, second.json()["id"])
    assert again["notices"] == second.json()["notices"]


def test_upload_and_evaluation_warnings_name_rule_and_place(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    token = make_user("w", "Warned")
    lines = chem_files.ajoo.decode().splitlines()
    header = lines[0].split(",")
    cells = lines[3].split(",")
    cells[header.index("U2")] = ""  # an empty U value counts as 0, with a warning
    lines[3] = ",".join(cells)
    created = accepted(
        client, token, competition[("chem", "validation")], "\n".join(lines).encode()
    )
    [warning] = created["upload_warnings"]
    assert (warning["rule"], warning["count"]) == ("chem.empty_value", 1)
    assert (warning["locations"][0]["row"], warning["locations"][0]["column"]) == (4, "U2")
    run_queue(db, settings)
    got = submission(client, token, created["id"])
    assert got["verdict"] == "scored"
    assert [w["rule"] for w in got["warnings"]] == ["chem.empty_value"]
    assert got["upload_warnings"] == created["upload_warnings"]


def test_a_failing_controller_shows_its_verdict_place_and_a_bounded_log_tail(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
) -> None:
    from server.queue.capabilities import Capabilities

    token = make_user("noisy", "Noisy")
    controller = (
        b"class controller:\n"
        b"    def __init__(self, system, d_control):\n"
        b"        for i in range(3000):\n"
        b"            print(f'chatter line {i}', flush=True)\n"
        b"    def get_input(self, state, position, target):\n"
        b"        raise RuntimeError('broken on purpose')\n"
    )
    created = accepted(
        client, token, competition[("robo", "validation")], controller, "controller.py"
    )
    small = settings.model_copy(update={"log_tail_bytes": 600})
    local = Capabilities("local", "tests: trusted")
    results = run_queue(db, small, worker_id="local-worker", capabilities=local)
    assert [str(r) for r in results] == ["recorded"]
    got = submission(client, token, created["id"])
    assert got["verdict"] == "runtime_error", got["message"]
    assert got["location"]["trajectory"] is not None
    assert got["location"]["step"] == 0
    tail = got["log_tail"]
    assert "broken on purpose" in tail  # the end of the output is kept ...
    assert len(tail.encode()) <= 600  # ... within the configured bound
    assert "chatter line 0\n" not in tail
    assert got["provenance"]["runner"]["runner"] == "local"
