"""Reruns: a new result set with identical scores (determinism), the old one untouched, an empty
diff; promotion and publication change what participants see; partial reruns; no quota charged."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from conftest import ChemFiles, run_queue, submission, upload
from fastapi.testclient import TestClient
from sqlalchemy import select
from tests_server_helpers import auth

from sandbox.verdicts import Verdict
from server.db.engine import Database
from server.db.models import Evaluation, ItemResult, SystemResult
from server.evaluation.job import EvaluationJob
from server.evaluation.outcome import Outcome
from server.settings import Settings


def snapshot(db: Database, result_set_id: int) -> list[tuple[Any, ...]]:
    """Everything stored for a result set, for before/after comparisons."""
    with db.read() as session:
        evals = session.scalars(
            select(Evaluation)
            .where(Evaluation.result_set_id == result_set_id)
            .order_by(Evaluation.id)
        ).all()
        out = []
        for e in evals:
            systems = session.execute(
                select(SystemResult.system, SystemResult.score).where(
                    SystemResult.evaluation_id == e.id
                )
            ).all()
            items = session.execute(
                select(ItemResult.item, ItemResult.score).where(ItemResult.evaluation_id == e.id)
            ).all()
            out.append(
                (
                    e.id,
                    e.submission_id,
                    e.state,
                    e.verdict,
                    e.score,
                    e.finished_at,
                    sorted(systems),
                    sorted(items),
                )
            )
        return out


def test_final_phase_rerun_is_deterministic_and_promotion_controls_visibility(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    ajoo, zero = make_user("a", "Ajoo"), make_user("z", "Zero")
    phase = competition[("chem", "final")]
    upload(client, ajoo, phase, chem_files.ajoo)
    zid = upload(client, zero, phase, chem_files.zero).json()["id"]
    run_queue(db, settings)
    client.post(f"/api/v1/phases/{phase}/publish", headers=auth(organizer))
    [initial] = client.get(f"/api/v1/phases/{phase}/result-sets", headers=auth(organizer)).json()
    before = snapshot(db, initial["id"])
    board_before = client.get(f"/api/v1/phases/{phase}/leaderboard", headers=auth(zero)).json()
    assert [r["team"] for r in board_before["rows"]] == ["Ajoo", "Zero"]
    quota_before = client.get(f"/api/v1/phases/{phase}", headers=auth(zero)).json()["quota_used"]

    assert (
        client.post(f"/api/v1/phases/{phase}/reruns", json={}, headers=auth(zero)).status_code
        == 403
    )
    created = client.post(
        f"/api/v1/phases/{phase}/reruns", json={"note": "final check"}, headers=auth(organizer)
    )
    assert created.status_code == 201
    rerun = created.json()
    assert (rerun["official"], rerun["parent_id"], rerun["counts"]) == (
        False,
        initial["id"],
        {"queued": 2},
    )
    early = client.post(f"/api/v1/result-sets/{rerun['id']}/promote", headers=auth(organizer))
    assert (early.status_code, early.json()["code"]) == (409, "result_set_incomplete")
    pending = client.get(f"/api/v1/result-sets/{rerun['id']}/diff", headers=auth(organizer)).json()
    assert pending["pending"] == 2

    run_queue(db, settings)
    done = client.get(f"/api/v1/result-sets/{rerun['id']}", headers=auth(organizer)).json()
    assert (done["counts"], done["progress"]) == ({"done": 2}, 1.0)
    assert snapshot(db, initial["id"]) == before  # the old result set is untouched
    after = snapshot(db, rerun["id"])
    assert [(s[1], s[3], s[4], s[6], s[7]) for s in after] == [
        (s[1], s[3], s[4], s[6], s[7]) for s in before
    ]
    diff = client.get(f"/api/v1/result-sets/{rerun['id']}/diff", headers=auth(organizer)).json()
    assert (diff["ranks"], diff["submissions"], diff["pending"]) == ([], [], 0)
    assert (
        client.get(f"/api/v1/phases/{phase}", headers=auth(zero)).json()["quota_used"]
        == quota_before
    )

    # participants see the published initial set until the promotion, then the rerun, which is
    # published as the phase was (promotion never silently withdraws an announced ranking)
    promoted = client.post(f"/api/v1/result-sets/{rerun['id']}/promote", headers=auth(organizer))
    assert (promoted.json()["official"], promoted.json()["published"]) == (True, True)
    sets = client.get(f"/api/v1/phases/{phase}/result-sets", headers=auth(organizer)).json()
    assert [s["official"] for s in sets] == [False, True]
    assert submission(client, zero, zid)["scores_hidden"] is False
    board_after = client.get(f"/api/v1/phases/{phase}/leaderboard", headers=auth(zero)).json()
    assert board_after["result_set_id"] == rerun["id"]
    assert [(r["team"], r["score"]) for r in board_after["rows"]] == [
        (r["team"], r["score"]) for r in board_before["rows"]
    ]
    actions = {
        e["action"] for e in client.get("/api/v1/admin/audit", headers=auth(organizer)).json()
    }
    assert {"result_set.rerun", "result_set.promoted", "phase.published"} <= actions


def test_partial_rerun_with_a_changed_evaluator_shows_in_diff_and_after_promotion(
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
    aid = upload(client, ajoo, phase, chem_files.ajoo).json()["id"]
    zid = upload(client, zero, phase, chem_files.zero).json()["id"]
    run_queue(db, settings)
    bad = client.post(
        f"/api/v1/phases/{phase}/reruns", json={"submissions": [999]}, headers=auth(organizer)
    )
    assert (bad.status_code, bad.json()["code"]) == (404, "submission_not_in_phase")
    rerun = client.post(
        f"/api/v1/phases/{phase}/reruns",
        json={"submissions": [zid], "name": "fix"},
        headers=auth(organizer),
    ).json()
    assert rerun["counts"] == {"queued": 1, "done": 1}  # Ajoo's result carried over as a copy

    def fixed_evaluator(job: EvaluationJob, progress: Any, should_stop: Any) -> Outcome:
        return Outcome(verdict=Verdict.SCORED, score=0.001)  # pretend the fix helps team Zero

    run_queue(db, settings, evaluate=fixed_evaluator)
    diff = client.get(f"/api/v1/result-sets/{rerun['id']}/diff", headers=auth(organizer)).json()
    assert [(c["team"], c["rank_before"], c["rank_after"]) for c in diff["ranks"]] == [
        ("Ajoo", 1, 2),
        ("Zero", 2, 1),
    ]
    assert [(c["submission_id"], c["score_after"]) for c in diff["submissions"]] == [(zid, 0.001)]
    board = client.get(f"/api/v1/phases/{phase}/leaderboard").json()
    assert [r["team"] for r in board["rows"]] == ["Ajoo", "Zero"]  # unchanged until promoted
    client.post(f"/api/v1/result-sets/{rerun['id']}/promote", headers=auth(organizer))
    board = client.get(f"/api/v1/phases/{phase}/leaderboard").json()
    assert [r["team"] for r in board["rows"]] == ["Zero", "Ajoo"]  # validation is public: at once
    # any two result sets of the phase can be compared: the old one against the promoted one ...
    sets = client.get(f"/api/v1/phases/{phase}/result-sets", headers=auth(organizer)).json()
    initial = next(s["id"] for s in sets if s["id"] != rerun["id"])
    url = f"/api/v1/result-sets/{rerun['id']}/diff"
    versus = client.get(url, params={"against": initial}, headers=auth(organizer)).json()
    assert (versus["before"], versus["after"]) == (initial, rerun["id"])
    assert [(c["team"], c["rank_before"], c["rank_after"]) for c in versus["ranks"]] == [
        ("Ajoo", 1, 2),
        ("Zero", 2, 1),
    ]
    assert client.get(url, headers=auth(organizer)).json()["ranks"] == []  # now the official one
    other = client.get(
        f"/api/v1/phases/{competition[('chem', 'final')]}/result-sets", headers=auth(organizer)
    ).json()[0]["id"]
    unrelated = client.get(url, params={"against": other}, headers=auth(organizer))
    assert (unrelated.status_code, unrelated.json()["code"]) == (409, "result_sets_unrelated")
    assert submission(client, ajoo, aid)["score"] is not None
    organizer_view = submission(client, organizer, zid)
    assert [e["result_set"] for e in organizer_view["evaluations"]] == ["initial", "fix"]
