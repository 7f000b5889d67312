"""kill -9 of an embedded worker process of a real ``lbd serve``:

* idle: the restarted worker still hears wake-ups (no lock of the dead one left held), so an
  upload is taken at once, not at the next poll (set to 30 s here);
* busy: its evaluation is back in the queue and taken by the other worker within seconds, not
  after the lease (30 s, the default) lapses: the supervisor notices the process exit.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import httpx
import pytest
from conftest import ChemFiles
from service_stack import Stack, phase_id, submission, submit, wait_for

pytestmark = pytest.mark.slow

#: the controller answers its first step after 25 s: the evaluation is busy for that long
SLOW_CONTROLLER = b"""import time


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        time.sleep(25)
        return [0.0] * self.p
"""


@contextmanager
def embedded_stack(data_dir: Path, **extra: str) -> Iterator[Stack]:
    """``lbd serve`` with its embedded worker processes (no Redis, no ``lbd worker``)."""
    env = {
        **{k: v for k, v in os.environ.items() if k != "LBD_DATABASE_URL"},
        "LBD_DATA_DIR": str(data_dir),
        "LBD_ROBO_JOBS": "1",
        "LBD_LEASE_SECONDS": "30",
        "LBD_HEARTBEAT_SECONDS": "1",
        "LBD_JANITOR_SECONDS": "0.5",
        "LBD_POLL_SECONDS": "30",
        **extra,
    }
    stack = Stack(data_dir, env)
    try:
        stack.start_serve()
        yield stack
    except BaseException:
        print(stack.dump_logs())
        raise
    finally:
        with suppress(Exception):
            stack.stop()


def alive_workers(http: httpx.Client, stack: Stack) -> list[dict[str, Any]]:
    return [w for w in http.get("/api/v1/admin/workers", headers=stack.org()).json() if w["alive"]]


def evaluation(http: httpx.Client, stack: Stack, sid: int) -> dict[str, Any]:
    view = http.get(f"/api/v1/submissions/{sid}", headers=stack.org()).json()
    [only] = view["evaluations"]
    return dict(only)


def test_an_idle_worker_killed_leaves_no_lock_behind(tmp_path: Path, chem_files: ChemFiles) -> None:
    with embedded_stack(tmp_path, LBD_WORKERS="1") as stack, stack.http() as http:
        [first] = wait_for(lambda: alive_workers(http, stack), 60, "the worker to register")
        time.sleep(2)  # idle: waiting for a wake-up
        os.kill(first["pid"], signal.SIGKILL)
        [second] = wait_for(
            lambda: [w for w in alive_workers(http, stack) if w["pid"] != first["pid"]],
            60,
            "the supervisor to restart the worker",
        )
        time.sleep(2)  # the new worker is idle too
        token = stack.user("woken", "Woken")
        sent = time.monotonic()
        sub = submit(http, token, phase_id(http, "chem", "validation"), "s.csv", chem_files.ajoo)
        wait_for(
            lambda: submission(http, token, sub["id"])["state"] != "queued",
            25,
            "the restarted worker to take the upload",
            every=0.1,
        )
        taken = time.monotonic() - sent
        print(f"upload taken by the restarted worker after {taken:.2f} s")
        assert taken < 10, f"taken after {taken:.1f} s: the wake-up did not reach the worker"
        done = wait_for(
            lambda: (s := submission(http, token, sub["id"]))["state"] == "done" and s, 120, "done"
        )
        assert done["verdict"] == "scored"
        assert evaluation(http, stack, sub["id"])["lease_owner"] == second["id"]


def test_a_busy_worker_killed_has_its_evaluation_taken_over_within_seconds(
    tmp_path: Path,
) -> None:
    extra = {"LBD_WORKERS": "2", "LBD_RUNNER": "local", "LBD_ALLOW_LOCAL_RUNNER": "true"}
    with embedded_stack(tmp_path, **extra) as stack, stack.http() as http:
        wait_for(lambda: len(alive_workers(http, stack)) == 2, 60, "both workers to register")
        token = stack.user("slow", "Slow")
        phase = phase_id(http, "robo", "validation")
        sub = submit(http, token, phase, "controller.py", SLOW_CONTROLLER)

        def busy() -> dict[str, Any] | None:
            ev = evaluation(http, stack, sub["id"])
            owners = [w for w in alive_workers(http, stack) if w["id"] == ev["lease_owner"]]
            return owners[0] if ev["state"] == "running" and owners else None

        victim = wait_for(busy, 60, "the evaluation to run", every=0.1)
        time.sleep(1)  # the controller is started and thinking
        os.kill(victim["pid"], signal.SIGKILL)
        killed = time.monotonic()

        def taken_over() -> dict[str, Any] | None:
            ev = evaluation(http, stack, sub["id"])
            moved = ev["state"] == "running" and ev["lease_owner"] not in (None, victim["id"])
            return ev if moved else None

        ev = wait_for(taken_over, 40, "another worker to take the evaluation over", every=0.1)
        recovery = time.monotonic() - killed
        print(f"evaluation taken over {recovery:.2f} s after kill -9")
        assert recovery < 10, f"taken over after {recovery:.1f} s"
        assert ev["attempts"] == 2
        events = http.get(
            "/api/v1/admin/audit",
            params={"subject": f"evaluation:{ev['id']}"},
            headers=stack.org(),
        ).json()
        requeued = [e for e in events if e["action"] == "evaluation.requeued"]
        assert [e["details"]["why"] for e in requeued] == ["worker_exited"]
        assert requeued[0]["details"]["worker"] == victim["id"]
        workers = http.get("/api/v1/admin/workers", headers=stack.org()).json()
        [gone] = [w for w in workers if w["id"] == victim["id"]]
        assert gone["stopped_at"] is not None
        cancelled = http.post(
            f"/api/v1/submissions/{sub['id']}/cancel", json={"refund": True}, headers=stack.org()
        )
        assert cancelled.status_code == 200
