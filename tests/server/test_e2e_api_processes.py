"""``lbd serve --api-processes 2`` end to end: uploads through either HTTP process reach the
supervisor's embedded worker by wake-up datagram (polling is set too slow to explain a prompt
evaluation), and both processes' leaderboard caches show every result at once."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from conftest import ChemFiles
from service_stack import Stack, finished, phase_id, submit, wait_for

pytestmark = pytest.mark.slow

AJOO_VALIDATION = 0.0841433490361742


def test_two_api_processes_one_executor(tmp_path: Path, chem_files: ChemFiles) -> None:
    env = {
        **{k: v for k, v in os.environ.items() if not k.startswith("LBD_")},
        "LBD_DATA_DIR": str(tmp_path),
        "LBD_POLL_SECONDS": "300",  # idle workers would look for work only every 5 minutes
        "LBD_DISPATCH_TIMEOUT_SECONDS": "600",  # and the janitor would re-dispatch even later
        "LBD_HEARTBEAT_SECONDS": "1",
    }
    stack = Stack(tmp_path, env)
    try:
        stack.start_serve("--api-processes", "2", "--workers", "1")
        with stack.http() as http:
            token = stack.user("ajoo", "Ajoo")
            phase = phase_id(http, "chem", "validation")
            first = submit(http, token, phase, "s.csv", chem_files.ajoo)
            done = wait_for(lambda: finished(http, token, first["id"]), 90, "the evaluation")
            assert done["score"] == pytest.approx(AJOO_VALIDATION, abs=1e-12)
            url = f"/api/v1/phases/{phase}/leaderboard"
            for _ in range(20):  # new connections: both processes answer, none is stale
                with stack.http() as fresh:
                    rows = fresh.get(url).json()["rows"]
                assert [(r["team"], r["submission_count"]) for r in rows] == [("Ajoo", 1)]
            zero = stack.user("zed", "Zero")
            second = submit(http, zero, phase, "z.csv", chem_files.zero)
            wait_for(lambda: finished(http, zero, second["id"]), 90, "the second evaluation")
            for _ in range(20):
                with stack.http() as fresh:
                    rows = fresh.get(url).json()["rows"]
                assert [r["team"] for r in rows] == ["Ajoo", "Zero"]
            queue = http.get("/api/v1/admin/queue", headers=stack.org()).json()
            assert len([w for w in queue["workers"] if w["alive"]]) == 1  # one executor
    except BaseException:
        print(stack.dump_logs())
        raise
    finally:
        stack.stop()
    log = (tmp_path / "serve.log").read_text()
    assert "with 2 API processes" in log
