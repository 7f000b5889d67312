"""OpenAPI document, problem+json everywhere, /healthz, /metrics, public downloads."""

from __future__ import annotations

import io
import zipfile
from collections.abc import Callable, Iterator

from conftest import BUNDLE, ChemFiles, run_queue, upload
from fastapi.testclient import TestClient
from tests_server_helpers import OPERATIONS, PROBLEM, api_operations, auth

from server.db.engine import Database
from server.settings import Settings


def test_openapi_documents_every_operation_and_problem_errors(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    assert spec["openapi"].startswith("3.")
    assert api_operations(spec) == OPERATIONS
    problem = spec["components"]["schemas"]["Problem"]
    assert {"type", "title", "status", "detail", "code"} <= set(problem["properties"])
    for method, path in OPERATIONS:
        responses = spec["paths"][path][method]["responses"]
        for status, response in responses.items():
            if status.startswith(("4", "5")) and status != "422":
                assert PROBLEM in response["content"], (method, path, status)
        if path.startswith("/api/v1/admin") or (
            method in {"post", "patch"} and path != "/api/v1/users"
        ):
            assert any(s in responses for s in ("401", "403")), (method, path)
    upload_op = spec["paths"]["/api/v1/phases/{phase_id}/submissions"]["post"]
    assert {"201", "413", "422", "429"} <= set(upload_op["responses"])
    assert "multipart/form-data" in upload_op["requestBody"]["content"]
    assert spec["components"]["securitySchemes"]["HTTPBearer"]["scheme"] == "bearer"


def test_unknown_routes_and_methods_are_problems(client: TestClient) -> None:
    missing = client.get("/api/v1/nothing-here")
    assert (missing.status_code, missing.headers["content-type"]) == (404, PROBLEM)
    assert missing.json()["code"] == "not_found"
    wrong = client.delete("/api/v1/competitions")
    assert (wrong.status_code, wrong.json()["code"]) == (405, "method_not_allowed")
    no_phase = client.get("/api/v1/phases/999")
    assert (no_phase.status_code, no_phase.json()["code"]) == (404, "phase_not_found")
    assert no_phase.json()["instance"] == "/api/v1/phases/999"
    bad_id = client.get("/api/v1/phases/abc")
    assert (bad_id.status_code, bad_id.json()["code"]) == (422, "request_invalid")


def test_competition_phases_and_2021_budgets(client: TestClient) -> None:
    comp = client.get("/api/v1/competitions/lbd2021").json()
    phases = {(t["name"], p["name"]): p for t in comp["tracks"] for p in t["phases"]}
    assert set(phases) == {
        ("chem", "validation"),
        ("chem", "final"),
        ("robo", "validation"),
        ("robo", "final"),
    }
    final = phases[("robo", "final")]
    assert (final["visibility"], final["published"]) == ("on_publish", False)
    assert phases[("robo", "validation")]["visibility"] == "public"
    budgets = final["budgets"]
    assert (budgets["first_answer_s"], budgets["per_trajectory_s"]) == (16.0, 32.0)
    assert budgets["total_s"] == 32.0 * 240  # 7680 s for 240 trajectories, SPEC.md 2.9
    assert budgets["step_answer_s"] == 0.08
    assert phases[("chem", "final")]["budgets"] == {}
    found = client.get("/api/v1/competitions/lbd2021/tracks/robo/phases/final").json()
    assert found["id"] == final["id"]
    assert client.get("/api/v1/competitions/nope").json()["code"] == "competition_not_found"


def test_phase_budgets_and_limits_are_checked(
    client: TestClient, competition: dict[tuple[str, str], int], organizer: str
) -> None:
    robo = competition[("robo", "validation")]
    changed = client.patch(
        f"/api/v1/phases/{robo}", json={"budgets": {"strict_2021": True}}, headers=auth(organizer)
    )
    assert changed.status_code == 200
    assert changed.json()["budgets"]["strict_2021"] is True
    assert changed.json()["budgets"]["first_answer_s"] == 16.0  # merged, not replaced
    for body, code in [
        ({"budgets": {"step_s": 1}}, "budgets_invalid"),
        ({"budgets": {"first_answer_s": -1}}, "budgets_invalid"),
        ({"limits": {"max_files": 3}}, "limits_invalid"),
        ({"limits": {"max_upload_bytes": 0}}, "limits_invalid"),
    ]:
        response = client.patch(f"/api/v1/phases/{robo}", json=body, headers=auth(organizer))
        assert (response.status_code, response.json()["code"]) == (409, code), body
    chem = competition[("chem", "validation")]
    response = client.patch(
        f"/api/v1/phases/{chem}", json={"budgets": {"total_s": 1}}, headers=auth(organizer)
    )
    assert response.json()["code"] == "budgets_invalid"


def test_downloads_offer_participant_data_only(client: TestClient) -> None:
    listed = client.get("/api/v1/competitions/lbd2021/tracks/chem/downloads").json()
    assert {d["name"] for d in listed} == {
        "submission_template.csv",
        "training_data.zip",
        "starter_kit.zip",
    }
    template = client.get(
        "/api/v1/competitions/lbd2021/tracks/chem/downloads/submission_template.csv"
    )
    assert template.content == (BUNDLE / "chem/starter_kit/submission_template.csv").read_bytes()
    training = client.get("/api/v1/competitions/lbd2021/tracks/chem/downloads/training_data.zip")
    with zipfile.ZipFile(io.BytesIO(training.content)) as zf:
        names = zf.namelist()
        assert len(names) == len(list((BUNDLE / "chem/training_data").iterdir()))
        first = sorted(names)[0]
        assert zf.read(first) == (BUNDLE / "chem" / first).read_bytes()
    again = client.get("/api/v1/competitions/lbd2021/tracks/chem/downloads/training_data.zip")
    assert again.content == training.content  # built once, deterministically
    for hidden in ("test_instances.csv", "..%2Ftest_instances.csv", "systems.json"):
        response = client.get(f"/api/v1/competitions/lbd2021/tracks/chem/downloads/{hidden}")
        assert response.status_code == 404
        assert b"system_01" not in response.content
    robo = client.get("/api/v1/competitions/lbd2021/tracks/robo/downloads").json()
    assert [d["name"] for d in robo] == ["controller.py", "training_trajectories.zip"]
    for d in robo + listed:  # every listed download is served, with its size
        got = client.get(d["url"])
        assert got.status_code == 200, d
        if d["size"] is not None:
            assert len(got.content) == d["size"], d


def test_the_robo_template_is_a_valid_submission(
    client: TestClient, competition: dict[tuple[str, str], int], make_user: Callable[..., str]
) -> None:
    template = client.get("/api/v1/competitions/lbd2021/tracks/robo/downloads/controller.py")
    assert template.headers["content-type"].startswith("text/x-python")
    assert b"def get_input(self, state, position, target)" in template.content
    token = make_user("t", "Templates")
    created = upload(
        client, token, competition[("robo", "validation")], template.content, "controller.py"
    )
    assert created.status_code == 201, created.text
    assert created.json()["upload_warnings"] == []


def test_healthz_and_metrics_report_queue_workers_and_verdicts(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    health = client.get("/healthz").json()
    assert health["status"] == "ok"
    assert health["schema_current"] is True
    token = make_user("m", "M")
    phase = competition[("chem", "validation")]
    upload(client, token, phase, chem_files.ajoo)
    upload(client, token, phase, chem_files.ajoo)
    before = client.get("/metrics")
    assert before.headers["content-type"].startswith("text/plain; version=0.0.4")
    assert "lbd_queue_depth 2\n" in before.text
    assert 'lbd_evaluations{track="chem",state="queued"} 2' in before.text
    run_queue(db, settings, worker_id="metrics-worker")
    after = client.get("/metrics").text
    assert "lbd_queue_depth 0\n" in after
    assert 'lbd_evaluations_finished{track="chem",verdict="scored"} 2' in after
    assert 'lbd_evaluation_duration_seconds_count{track="chem"} 2' in after
    assert 'lbd_evaluation_duration_seconds_bucket{track="chem",le="+Inf"} 2' in after
    assert 'lbd_worker_up{worker="metrics-worker"} 1' in after
    assert "lbd_worker_heartbeat_timestamp_seconds{" in after
    # every sample line parses as name{labels} value
    for line in after.splitlines():
        if line and not line.startswith("#"):
            name, value = line.rsplit(" ", 1)
            float(value)
            assert name.split("{")[0].startswith("lbd_")


def test_queue_status_for_organizers(
    client: TestClient,
    organizer: str,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    token = make_user("s", "S")
    upload(client, token, competition[("chem", "validation")], chem_files.ajoo)
    queue = client.get("/api/v1/admin/queue", headers=auth(organizer)).json()
    assert queue["depth"] == 1
    assert queue["by_track"]["chem"]["queued"] == 1
    assert queue["oldest_queued_age_s"] >= 0
    assert queue["robo_isolation"].startswith("none")


def test_bodies_over_the_global_cap_are_refused_before_parsing(
    settings: Settings, db: Database, competition: dict[tuple[str, str], int], organizer: str
) -> None:
    from server.app import create_app

    small = settings.model_copy(update={"max_upload_bytes": 1000})
    with TestClient(create_app(small, database=db)) as client:
        phase = competition[("chem", "validation")]
        declared = client.post(
            f"/api/v1/phases/{phase}/submissions",
            files={"file": ("big.csv", b"x" * 200_000)},
            headers=auth(organizer),
        )
        assert (declared.status_code, declared.headers["content-type"]) == (413, PROBLEM)
        assert declared.json()["code"] == "upload_too_large"

        def chunks() -> Iterator[bytes]:
            for _ in range(100):
                yield b"y" * 10_000

        streamed = client.post(
            f"/api/v1/phases/{phase}/submissions",
            content=chunks(),
            headers={**auth(organizer), "content-type": "multipart/form-data; boundary=zz"},
        )
        assert (streamed.status_code, streamed.json()["code"]) == (413, "upload_too_large")
        assert client.get("/healthz").status_code == 200


def test_an_unexpected_error_is_a_problem_without_details(
    settings: Settings, db: Database, competition: dict[tuple[str, str], int]
) -> None:
    from server.app import create_app

    app = create_app(settings, database=db)

    @app.get("/api/v1/test-boom")
    def boom() -> None:
        raise RuntimeError("secret internals")

    with TestClient(app, raise_server_exceptions=False) as client:
        response = client.get("/api/v1/test-boom")
    assert (response.status_code, response.headers["content-type"]) == (500, PROBLEM)
    assert response.json()["code"] == "internal_error"
    assert "secret internals" not in response.text
