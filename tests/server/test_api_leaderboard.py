"""Leaderboard JSON: ranks from real evaluations, counting rules, per-system columns, counts."""

from __future__ import annotations

from collections.abc import Callable

import pytest
from conftest import ChemFiles, run_queue, submission, upload
from fastapi.testclient import TestClient
from tests_server_helpers import auth

from server.db.engine import Database
from server.settings import Settings

# ACCEPTANCE.md: validation phase, Ajoo 0.084143, every U = 0.0 0.945252
AJOO_VALIDATION, ZERO_VALIDATION = 0.084143, 0.945252


def test_ranks_columns_and_counting_rules(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    ajoo, zero = make_user("a", "Ajoo"), make_user("z", "Zero")
    phase = competition[("chem", "validation")]
    first = upload(client, ajoo, phase, chem_files.ajoo).json()["id"]
    upload(client, zero, phase, chem_files.zero)
    second = upload(client, ajoo, phase, chem_files.zero).json()["id"]  # a worse, later one
    run_queue(db, settings)

    board = client.get(f"/api/v1/phases/{phase}/leaderboard").json()
    assert board["counting_rule"] == "best"
    assert board["active"] == 0
    rows = board["rows"]
    assert [(r["rank"], r["team"], r["submission_count"]) for r in rows] == [
        (1, "Ajoo", 2),
        (2, "Zero", 1),
    ]
    assert rows[0]["submission_id"] == first
    assert rows[0]["score"] == pytest.approx(AJOO_VALIDATION, abs=5e-7)
    assert rows[1]["score"] == pytest.approx(ZERO_VALIDATION, abs=5e-7)
    assert sorted(rows[0]["systems"]) == [
        "system_01",
        "system_03",
        "system_05",
        "system_07",
        "system_09",
        "system_11",
    ]
    assert rows[0]["kinds"] == {}

    # the same results under "last": Ajoo's later zero file counts and ties with team Zero
    client.patch(f"/api/v1/phases/{phase}", json={"counting_rule": "last"}, headers=auth(organizer))
    rows = client.get(f"/api/v1/phases/{phase}/leaderboard").json()["rows"]
    assert [(r["rank"], r["team"]) for r in rows] == [
        (1, "Zero"),
        (1, "Ajoo"),
    ]  # tie: earlier first
    assert rows[1]["submission_id"] == second
    assert rows[0]["score"] == rows[1]["score"]

    # "selected": the team chooses its first one
    client.patch(
        f"/api/v1/phases/{phase}", json={"counting_rule": "selected"}, headers=auth(organizer)
    )
    client.post(f"/api/v1/submissions/{first}/select", headers=auth(ajoo))
    rows = client.get(f"/api/v1/phases/{phase}/leaderboard").json()["rows"]
    assert next((r["team"], r["submission_id"]) for r in rows) == ("Ajoo", first)


def test_unscored_team_ranks_last_and_queue_shows_active(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    good, bad = make_user("g", "Good"), make_user("b", "Bad")
    phase = competition[("chem", "validation")]
    upload(client, good, phase, chem_files.ajoo)
    assert client.get(f"/api/v1/phases/{phase}/leaderboard").json()["active"] == 1
    bad_id = upload(client, bad, phase, chem_files.ajoo).json()["id"]
    from server.evaluation.outcome import Outcome
    from server.evaluation.run import evaluate

    def fail_for_bad(job, progress, should_stop):  # type: ignore[no-untyped-def]
        if job.submission_id == bad_id:  # a platform failure on every attempt
            return Outcome.platform_error("disk on fire")
        return evaluate(job, progress=progress, should_stop=should_stop)

    run_queue(db, settings, evaluate=fail_for_bad)
    rows = client.get(f"/api/v1/phases/{phase}/leaderboard").json()["rows"]
    assert [(r["rank"], r["team"], r["score"] is None) for r in rows] == [
        (1, "Good", False),
        (2, "Bad", True),
    ]
    failed = submission(client, bad, bad_id)
    assert (failed["verdict"], failed["charged"]) == ("platform_error", False)  # refunded
    assert failed["evaluations"] is None  # participants do not see the evaluation list
    assert client.get(f"/api/v1/phases/{phase}", headers=auth(bad)).json()["quota_used"] == 0
