"""A promoted result set holds every active submission of its phase: uploads that arrive while a
rerun is in progress are evaluated into it too, the diff names them, and a set that still lacks
some (uploaded after it finished, or a set gone stale) is completed before it can be promoted.
Promoting a rerun of a published phase keeps the phase published. SQLite and PostgreSQL."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from conftest import ChemFiles, accepted, run_queue, submission
from fastapi.testclient import TestClient
from sqlalchemy import select
from tests_server_helpers import auth

from server.db.engine import Database
from server.db.models import Evaluation
from server.settings import Settings
from server.web.session import COOKIE, csrf_token


def rerun(client: TestClient, organizer: str, phase: int, **body: Any) -> dict[str, Any]:
    created = client.post(f"/api/v1/phases/{phase}/reruns", json=body, headers=auth(organizer))
    assert created.status_code == 201, created.text
    out: dict[str, Any] = created.json()
    return out


def promote(client: TestClient, organizer: str, result_set_id: int) -> Any:
    return client.post(f"/api/v1/result-sets/{result_set_id}/promote", headers=auth(organizer))


def evaluated_in(db: Database, result_set_id: int) -> dict[int, str]:
    """submission id -> state of its evaluation in the result set."""
    with db.read() as session:
        rows = session.execute(
            select(Evaluation.submission_id, Evaluation.state).where(
                Evaluation.result_set_id == result_set_id
            )
        ).all()
    return {sid: state.value for sid, state in rows}


def test_an_upload_during_a_rerun_is_evaluated_into_it_and_counts_after_promotion(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    phase = competition[("chem", "final")]  # counting rule: the team's last submission
    team = make_user("late", "Late")
    other = make_user("early", "Early")
    first = accepted(client, team, phase, chem_files.ajoo)["id"]
    theirs = accepted(client, other, phase, chem_files.ajoo)["id"]
    run_queue(db, settings)
    official = client.get(f"/api/v1/phases/{phase}/leaderboard", headers=auth(organizer)).json()
    r = rerun(client, organizer, phase, name="final-rerun")
    assert r["counts"] == {"queued": 2}

    newer = accepted(client, team, phase, chem_files.zero)  # while the rerun is in progress
    assert evaluated_in(db, r["id"]) == {first: "queued", theirs: "queued", newer["id"]: "queued"}
    assert evaluated_in(db, official["result_set_id"])[newer["id"]] == "queued"
    quota = client.get(f"/api/v1/phases/{phase}", headers=auth(team)).json()["quota_used"]
    assert quota == 2  # charged once, whatever it is evaluated into

    run_queue(db, settings)
    diff = client.get(f"/api/v1/result-sets/{r['id']}/diff", headers=auth(organizer)).json()
    assert diff["joined"] == [newer["id"]]
    assert diff["missing"] == []
    promoted = promote(client, organizer, r["id"])
    assert promoted.status_code == 200, promoted.text
    board = client.get(f"/api/v1/phases/{phase}/leaderboard", headers=auth(organizer)).json()
    assert board["result_set_id"] == r["id"]
    counting = {row["team"]: row["submission_id"] for row in board["rows"]}
    assert counting == {"Late": newer["id"], "Early": theirs}
    seen = submission(client, team, newer["id"])
    assert seen["state"] == "done"  # its evaluation is in the official set, not "not_in_..."
    assert seen["charged"] is True


def test_a_set_missing_submissions_is_completed_before_it_can_be_promoted(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    phase = competition[("chem", "validation")]
    team = make_user("t", "Team")
    first = accepted(client, team, phase, chem_files.zero)["id"]
    run_queue(db, settings)
    finished = rerun(client, organizer, phase, name="finished")
    run_queue(db, settings)  # the rerun is done: it no longer follows new uploads ...
    after = accepted(client, team, phase, chem_files.ajoo)["id"]
    run_queue(db, settings)
    assert set(evaluated_in(db, finished["id"])) == {first}
    diff = client.get(f"/api/v1/result-sets/{finished['id']}/diff", headers=auth(organizer)).json()
    assert diff["missing"] == [after]
    assert [s["submission_id"] for s in diff["submissions"]] == [after]

    # ... so promoting it first evaluates what it lacks, and says so
    refused = promote(client, organizer, finished["id"])
    assert refused.status_code == 409
    problem = refused.json()
    assert problem["code"] == "result_set_incomplete"
    assert problem["missing"] == [after]
    assert "queued" in problem["detail"]
    assert evaluated_in(db, finished["id"]) == {first: "done", after: "queued"}
    board = client.get(f"/api/v1/phases/{phase}/leaderboard").json()
    assert board["result_set_id"] != finished["id"]  # nothing was promoted
    run_queue(db, settings)
    promoted = promote(client, organizer, finished["id"])
    assert promoted.status_code == 200, promoted.text
    board = client.get(f"/api/v1/phases/{phase}/leaderboard").json()
    assert (board["result_set_id"], board["rows"][0]["submission_id"]) == (finished["id"], after)

    # a set gone stale (another one was promoted after it was made) is completed the same way
    stale = rerun(client, organizer, phase, name="stale", submissions=[first])
    fresh = rerun(client, organizer, phase, name="fresh")
    run_queue(db, settings)
    assert promote(client, organizer, fresh["id"]).status_code == 200
    newest = accepted(client, team, phase, chem_files.ajoo)["id"]
    run_queue(db, settings)
    assert newest not in evaluated_in(db, stale["id"])
    again = promote(client, organizer, stale["id"])
    assert (again.status_code, again.json()["missing"]) == (409, [newest])
    run_queue(db, settings)
    assert promote(client, organizer, stale["id"]).status_code == 200
    assert set(evaluated_in(db, stale["id"])) == {first, after, newest}


def test_promoting_a_rerun_of_a_published_phase_keeps_it_published(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    phase = competition[("chem", "final")]
    team = make_user("p", "Pub")
    sid = accepted(client, team, phase, chem_files.ajoo)["id"]
    run_queue(db, settings)
    published = client.post(f"/api/v1/phases/{phase}/publish", headers=auth(organizer))
    assert published.status_code == 200
    before = client.get(f"/api/v1/phases/{phase}/leaderboard", headers=auth(team)).json()
    assert before["hidden"] is False
    r = rerun(client, organizer, phase)
    run_queue(db, settings)
    promoted = promote(client, organizer, r["id"])
    assert promoted.status_code == 200
    assert (promoted.json()["official"], promoted.json()["published"]) == (True, True)
    after = client.get(f"/api/v1/phases/{phase}/leaderboard", headers=auth(team)).json()
    assert (after["hidden"], after["result_set_id"]) == (False, r["id"])
    assert [(x["team"], x["score"]) for x in after["rows"]] == [
        (x["team"], x["score"]) for x in before["rows"]
    ]
    assert submission(client, team, sid)["scores_hidden"] is False
    audit = client.get(
        "/api/v1/admin/audit", params={"action": "result_set.promoted"}, headers=auth(organizer)
    ).json()
    assert audit[0]["details"]["published"] is True

    # withdrawn publication stays withdrawn through the next promotion
    client.post(f"/api/v1/phases/{phase}/publish?published=false", headers=auth(organizer))
    r2 = rerun(client, organizer, phase)
    run_queue(db, settings)
    promoted = promote(client, organizer, r2["id"])
    assert promoted.json()["published"] is False
    hidden = client.get(f"/api/v1/phases/{phase}/leaderboard", headers=auth(team)).json()
    assert hidden["hidden"] is True


def test_the_organizer_page_completes_a_set_before_promoting_it(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    phase = competition[("chem", "validation")]
    team = make_user("w", "Web")
    accepted(client, team, phase, chem_files.zero)
    run_queue(db, settings)
    r = rerun(client, organizer, phase)
    run_queue(db, settings)
    late = accepted(client, team, phase, chem_files.ajoo)["id"]
    run_queue(db, settings)
    page = TestClient(client.app, follow_redirects=False)
    assert page.post("/sign-in", data={"token": organizer}).status_code == 303
    form = {"csrf": csrf_token(page.cookies[COOKIE]), "result_set": str(r["id"])}
    url = "/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets"
    shown = page.get(url, params={"from": r["parent_id"], "to": r["id"]}).text
    assert f"1 submission of the phase is not in result set {r['id']}" in shown
    first = page.post(f"{url}/promote", data=form)
    assert first.status_code == 303
    # the outcome is a one-shot message of the session, shown on the page redirected to
    assert "Not promoted" in page.get(first.headers["location"]).text
    assert evaluated_in(db, r["id"])[late] == "queued"
    run_queue(db, settings)
    second = page.post(f"{url}/promote", data=form)
    assert second.status_code == 303
    assert f"Result set {r['id']} is now official" in page.get(second.headers["location"]).text
    assert client.get(f"/api/v1/phases/{phase}/leaderboard").json()["result_set_id"] == r["id"]
