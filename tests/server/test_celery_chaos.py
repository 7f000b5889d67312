"""Chaos with ``LBD_QUEUE=celery`` and a real Redis: ``lbd serve`` and ``lbd worker`` processes
on one database, a private ``redis-server`` we can kill.

* a message the broker lost is re-dispatched by the janitor;
* Redis restarted (every message gone) in the middle of a run: nothing is lost, nothing is
  recorded twice;
* ``kill -9`` of the worker in the middle of a ROBO evaluation: another worker finishes it,
  recorded once, no container left (Docker);
* the same on PostgreSQL with every queue setting at its default, timed: another worker has the
  evaluation within 10 s of the kill (the lease lapses, the janitor requeues it), and the
  successor's own long run is never taken away from it;
* SIGTERM drains: the evaluation is handed back (attempt not counted) and finished elsewhere.
"""

from __future__ import annotations

import io
import os
import signal
import time
import zipfile
from contextlib import suppress
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
import pytest
from conftest import ChemFiles, _empty_postgres
from service_stack import (
    Stack,
    audit_actions,
    auth,
    celery_stack,
    finished,
    phase_id,
    redis_server,
    submission,
    submit,
    wait_for,
    wait_until_running,
)

pytestmark = [pytest.mark.redis, pytest.mark.slow]

AJOO_VALIDATION = 0.0841433490361742  # ACCEPTANCE.md (6 decimals printed); full precision here
ZERO_CONTROLLER = b"""class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return [0.0] * self.p
"""


def _zip(files: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return buffer.getvalue()


def _evaluation(stack: Stack, http: httpx.Client, sid: int) -> dict[str, Any]:
    view = http.get(f"/api/v1/submissions/{sid}", headers=stack.org()).json()
    [evaluation] = view["evaluations"]
    return dict(evaluation)


def test_the_janitor_redispatches_a_message_the_broker_lost(
    tmp_path: Path, database_url: str, chem_files: ChemFiles
) -> None:
    with (
        redis_server(tmp_path) as redis,
        celery_stack(tmp_path, redis.url, LBD_DATABASE_URL=database_url) as stack,
        stack.http() as http,
    ):
        token = stack.user("lost", "Lost")
        sub = submit(http, token, phase_id(http, "chem", "validation"), "s.csv", chem_files.ajoo)
        broker = redis.client()
        wait_for(lambda: broker.llen("lbd.chem") == 1, 20, "the message to reach Redis")
        assert broker.delete("lbd.chem") == 1  # the broker "loses" it; no worker has seen it
        stack.start_worker("--tracks", "chem")
        done = wait_for(lambda: finished(http, token, sub["id"]), 120, "the re-dispatched run")
        assert done["verdict"] == "scored"
        assert done["score"] == pytest.approx(AJOO_VALIDATION, abs=1e-12)
        evaluation = _evaluation(stack, http, sub["id"])
        assert evaluation["attempts"] == 1
        assert audit_actions(stack, http, evaluation["id"]) == [
            "evaluation.claimed",
            "evaluation.finished",
        ]
        redispatched = http.get(
            "/api/v1/admin/audit", params={"action": "queue.redispatched"}, headers=stack.org()
        ).json()
        assert any(evaluation["id"] in e["details"]["evaluations"] for e in redispatched)


def test_redis_restart_in_the_middle_of_a_run_loses_nothing(
    tmp_path: Path, database_url: str, chem_files: ChemFiles
) -> None:
    with (
        redis_server(tmp_path) as redis,
        celery_stack(tmp_path, redis.url, LBD_DATABASE_URL=database_url) as stack,
        stack.http() as http,
    ):
        stack.start_worker("--tracks", "chem")
        stack.start_worker("--tracks", "chem")
        token = stack.user("steady", "Steady")
        phase = phase_id(http, "chem", "validation")
        http.patch(f"/api/v1/phases/{phase}", json={"unlimited_quota": True}, headers=stack.org())
        before = [submit(http, token, phase, "s.csv", chem_files.ajoo)["id"] for _ in range(6)]
        wait_for(lambda: finished(http, token, before[0]), 120, "the first evaluation")
        redis.kill()  # every queued message is gone; workers and the dispatcher lose Redis
        during = [submit(http, token, phase, "s.csv", chem_files.ajoo)["id"] for _ in range(3)]
        redis.start()
        after = [submit(http, token, phase, "s.csv", chem_files.ajoo)["id"] for _ in range(2)]
        everything = before + during + after

        def all_done() -> list[dict[str, Any]] | None:
            rows = [finished(http, token, sid) for sid in everything]
            return None if any(r is None for r in rows) else rows  # type: ignore[return-value]

        rows = wait_for(all_done, 300, "every evaluation to finish", every=1.0)
        assert [r["verdict"] for r in rows] == ["scored"] * len(everything)
        assert all(r["score"] == pytest.approx(AJOO_VALIDATION, abs=1e-12) for r in rows)
        for sid in everything:  # recorded exactly once, in one evaluation
            evaluation = _evaluation(stack, http, sid)
            assert audit_actions(stack, http, evaluation["id"]).count("evaluation.finished") == 1
        me = http.get(f"/api/v1/phases/{phase}", headers=auth(token)).json()
        assert me["quota_used"] == len(everything)
        queue = http.get("/api/v1/admin/queue", headers=stack.org()).json()
        assert queue["depth"] == 0
        assert {k: n for k, n in queue["by_state"].items() if n} == {"done": len(everything)}


@pytest.mark.docker
def test_worker_killed_mid_robo_is_finished_by_another_worker(tmp_path: Path) -> None:
    import docker

    with (
        redis_server(tmp_path) as redis,
        celery_stack(tmp_path, redis.url) as stack,
        stack.http() as http,
    ):
        first = stack.start_worker()
        second = stack.start_worker()
        token = stack.user("phoenix", "Phoenix")
        phase = phase_id(http, "robo", "validation")
        queue = http.get("/api/v1/admin/queue", headers=stack.org()).json()
        assert queue["robo_isolation"] == "docker"
        sub = submit(http, token, phase, "zero.zip", _zip({"controller.py": ZERO_CONTROLLER}))

        def busy() -> dict[str, Any] | None:
            progress = submission(http, token, sub["id"])
            if progress["progress"]["done"] < 20:
                return None
            for w in http.get("/api/v1/admin/workers", headers=stack.org()).json():
                if w["alive"] and w["current_evaluation_id"] is not None:
                    return dict(w)
            return None

        victim = wait_for(busy, 300, "the ROBO evaluation to be under way", every=0.5)
        [killed] = [p for p in (first, second) if p.pid == victim["pid"]]
        os.kill(victim["pid"], signal.SIGKILL)
        killed.wait(10)  # we are its parent: reap it, as init does in a container
        done = wait_for(lambda: finished(http, token, sub["id"]), 600, "the successor", 1.0)
        assert done["verdict"] == "scored", done["message"]
        assert done["score"] == pytest.approx(100.0, abs=1e-6)  # ACCEPTANCE.md: zero = 100
        assert done["progress"] == {"done": 240, "total": 240}
        evaluation = _evaluation(stack, http, sub["id"])
        assert evaluation["attempts"] == 2
        assert evaluation["lease_owner"] != victim["id"]
        assert done["provenance"]["worker_id"] != victim["id"]
        assert audit_actions(stack, http, evaluation["id"]) == [
            "evaluation.claimed",
            "evaluation.requeued",
            "evaluation.claimed",
            "evaluation.finished",
        ]
        assert len(done["systems"]) == 12
    client = docker.from_env()
    left = [
        c.name
        for c in client.containers.list(all=True, filters={"label": "lbd.sandbox=1"})
        if c.labels.get("lbd.owner", "").startswith(f"{victim['pid']}:")
    ]
    client.close()
    assert left == []


def _descendants(pid: int) -> list[int]:
    """The processes below ``pid`` (to clean up after killing it: a local-runner controller is
    a session of its own and outlives its worker)."""
    found: list[int] = []
    try:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return found
    for child in map(int, children):
        found += [child, *_descendants(child)]
    return found


@pytest.mark.postgres
def test_kill_9_of_a_busy_worker_is_recovered_within_seconds_with_the_default_leases(
    tmp_path: Path, postgres_url: str
) -> None:
    from server.settings import Settings

    _empty_postgres(postgres_url)
    defaults = Settings()
    local = {"LBD_RUNNER": "local", "LBD_ALLOW_LOCAL_RUNNER": "true"}  # trusted controller
    with (
        redis_server(tmp_path) as redis,
        celery_stack(
            tmp_path,
            redis.url,
            LBD_DATABASE_URL=postgres_url,
            LBD_DISPATCH_TIMEOUT_SECONDS=str(defaults.dispatch_timeout_seconds),
            **local,
        ) as stack,
        stack.http() as http,
    ):
        queue_settings = ("LEASE", "HEARTBEAT", "JANITOR", "POLL", "DISPATCH_TIMEOUT")
        assert not {f"LBD_{n}_SECONDS" for n in queue_settings} & set(os.environ)
        first, second = stack.start_worker(), stack.start_worker()
        token = stack.user("lazarus", "Lazarus")
        phase = phase_id(http, "robo", "validation")
        sub = submit(http, token, phase, "controller.py", ZERO_CONTROLLER)

        def busy() -> dict[str, Any] | None:
            evaluation = _evaluation(stack, http, sub["id"])
            assert evaluation["state"] != "done", "finished before it could be interrupted"
            return evaluation if evaluation["progress"]["done"] >= 20 else None

        victim_eval = wait_for(busy, 300, "the ROBO evaluation to be under way", every=0.1)
        owner = victim_eval["lease_owner"]
        [victim] = [p for p in (first, second) if owner.endswith(f":{p.pid}")]
        orphans = _descendants(victim.pid)
        os.kill(victim.pid, signal.SIGKILL)
        killed = time.monotonic()
        victim.wait(10)

        def taken_over() -> dict[str, Any] | None:
            ev = _evaluation(stack, http, sub["id"])
            moved = ev["state"] == "running" and ev["lease_owner"] not in (None, owner)
            return ev if moved else None

        successor = wait_for(taken_over, 60, "another worker to take it over", every=0.05)
        recovery = time.monotonic() - killed
        for pid in orphans:
            with suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        margins = []  # how close the successor's lease came to lapsing while it ran
        while (done := finished(http, token, sub["id"])) is None:
            ev = _evaluation(stack, http, sub["id"])
            if ev["state"] == "running" and ev["lease_expires_at"]:
                expires = datetime.fromisoformat(ev["lease_expires_at"])
                margins.append((expires - datetime.now(expires.tzinfo)).total_seconds())
            time.sleep(0.2)
        print(
            f"kill -9 recovered in {recovery:.2f} s (lease {defaults.lease_seconds:g} s, "
            f"heartbeat {defaults.heartbeat_seconds:g} s, janitor {defaults.janitor_seconds:g} s); "
            f"successor's lease margin min {min(margins):.2f} s over {len(margins)} polls"
        )
        assert recovery < 10, f"taken over {recovery:.1f} s after kill -9"
        assert done["verdict"] == "scored", done["message"]
        assert done["score"] == pytest.approx(100.0, abs=1e-6)  # ACCEPTANCE.md: zero = 100
        assert done["progress"] == {"done": 240, "total": 240}
        evaluation = _evaluation(stack, http, sub["id"])
        assert evaluation["attempts"] == 2
        assert done["provenance"]["worker_id"] == successor["lease_owner"]
        events = http.get(
            "/api/v1/admin/audit",
            params={"subject": f"evaluation:{evaluation['id']}"},
            headers=stack.org(),
        ).json()
        assert [e["action"] for e in reversed(events)] == [
            "evaluation.claimed",
            "evaluation.requeued",
            "evaluation.claimed",
            "evaluation.finished",
        ]  # scored exactly once, and the successor's lease never lapsed
        [requeued] = [e for e in events if e["action"] == "evaluation.requeued"]
        assert requeued["details"]["why"] == "lease_expired"


def test_sigterm_drains_a_worker_and_its_evaluation_is_finished_elsewhere(
    tmp_path: Path,
) -> None:
    local = {"LBD_RUNNER": "local", "LBD_ALLOW_LOCAL_RUNNER": "true"}  # trusted controller
    with (
        redis_server(tmp_path) as redis,
        celery_stack(tmp_path, redis.url, LBD_DRAIN_SECONDS="1", **local) as stack,
        stack.http() as http,
    ):
        draining = stack.start_worker()
        token = stack.user("calm", "Calm")
        phase = phase_id(http, "robo", "validation")
        sub = submit(http, token, phase, "controller.py", ZERO_CONTROLLER)

        def under_way() -> bool:
            progress = submission(http, token, sub["id"])
            assert progress["state"] != "done", f"finished before the drain: {progress}"
            return bool(progress["progress"]["done"] >= 5)

        wait_for(under_way, 300, "the ROBO evaluation to be under way")
        draining.send_signal(signal.SIGTERM)
        assert draining.wait(60) == 0  # handed back within the drain time, clean exit
        evaluation = _evaluation(stack, http, sub["id"])
        assert evaluation["state"] == "queued"
        assert evaluation["attempts"] == 0  # the interrupted attempt is not counted
        stack.start_worker()
        done = wait_for(lambda: finished(http, token, sub["id"]), 600, "the next worker", 1.0)
        assert done["verdict"] == "scored", done["message"]
        assert done["score"] == pytest.approx(100.0, abs=1e-6)
        evaluation = _evaluation(stack, http, sub["id"])
        assert evaluation["attempts"] == 1
        assert audit_actions(stack, http, evaluation["id"]) == [
            "evaluation.claimed",
            "evaluation.released",
            "evaluation.claimed",
            "evaluation.finished",
        ]
        workers = http.get("/api/v1/admin/workers", headers=stack.org()).json()
        gone = [w for w in workers if w["pid"] == draining.pid]
        assert len(gone) == 1
        assert gone[0]["stopped_at"] is not None


def test_a_worker_whose_ack_failed_during_a_redis_outage_keeps_evaluating(
    tmp_path: Path, chem_files: ChemFiles
) -> None:
    with (
        redis_server(tmp_path) as redis,
        celery_stack(tmp_path, redis.url) as stack,
        stack.http() as http,
    ):
        stack.start_worker("--tracks", "chem")
        token = stack.user("acker", "Acker")
        phase = phase_id(http, "chem", "validation")
        first = submit(http, token, phase, "s.csv", chem_files.ajoo)
        wait_until_running(http, token, first["id"])
        redis.kill()  # the task finishes while Redis is down: its acknowledgement fails
        wait_for(lambda: finished(http, token, first["id"]), 120, "the first evaluation")
        redis.start()
        second = submit(http, token, phase, "s.csv", chem_files.ajoo)
        done = wait_for(lambda: finished(http, token, second["id"]), 120, "the next evaluation")
        assert done["verdict"] == "scored"
        assert done["score"] == pytest.approx(AJOO_VALIDATION, abs=1e-12)
