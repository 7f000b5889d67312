"""``lbd worker --check`` beside a real ``lbd worker`` (Celery, a private ``redis-server`` we can
kill): the probe follows what the worker's consumer really does.

* started: healthy once registered and consuming;
* Redis gone while idle: unhealthy (the consumer lost the broker), healthy again once it is back;
* an evaluation that finishes while Redis is down loses its acknowledgement, after which the
  consumer takes no more messages (Celery 5.7): unhealthy, named so, once it is idle -- though
  the database fallback still finishes the next evaluation;
* SIGTERM: unhealthy, no worker runs here any more.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from conftest import ChemFiles
from service_stack import (
    LBD,
    Stack,
    celery_stack,
    finished,
    phase_id,
    redis_server,
    stop_process,
    submit,
    wait_for,
    wait_until_running,
)

pytestmark = [pytest.mark.redis, pytest.mark.slow]


def _check(stack: Stack) -> tuple[int, str]:
    """``lbd worker --check`` with the worker's own environment, as the healthcheck runs it."""
    proc = subprocess.run(
        [str(LBD), "worker", "--check"],
        env=stack.env, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert proc.stdout.count("\n") == 1, proc.stdout + proc.stderr
    return proc.returncode, proc.stdout.strip()


def _until(stack: Stack, code: int, words: str, timeout: float = 60) -> str:
    """Probe until it exits ``code`` with ``words`` in its line; that line."""
    seen: list[str] = []

    def probed() -> str | None:
        got, line = _check(stack)
        seen.append(line)
        return line if got == code and words in line else None

    try:
        found: str = wait_for(probed, timeout, f"`lbd worker --check` {code}: {words}", every=0.5)
    except AssertionError:
        raise AssertionError(f"probe said: {seen[-5:]}") from None
    return found


def test_the_probe_follows_the_worker_s_consumer(tmp_path: Path, chem_files: ChemFiles) -> None:
    with (
        redis_server(tmp_path) as redis,
        celery_stack(tmp_path, redis.url) as stack,
        stack.http() as http,
    ):
        assert _check(stack)[0] == 1  # no worker yet
        worker = stack.start_worker("--tracks", "chem")
        line = _until(stack, 0, "idle, consuming")
        assert f":{worker.pid}" in line  # this worker, found through its state file

        redis.kill()
        _until(stack, 1, "lost the broker")
        redis.start()
        _until(stack, 0, "idle, consuming")

        token = stack.user("prober", "Prober")
        phase = phase_id(http, "chem", "validation")
        first = submit(http, token, phase, "s.csv", chem_files.ajoo)
        wait_until_running(http, token, first["id"])
        redis.kill()  # the evaluation finishes while Redis is down: its acknowledgement fails
        wait_for(lambda: finished(http, token, first["id"]), 120, "the first evaluation")
        redis.start()
        _until(stack, 1, "takes no messages")
        # still working through the database fallback, as the probe's reason says
        second = submit(http, token, phase, "s.csv", chem_files.ajoo)
        done = wait_for(lambda: finished(http, token, second["id"]), 120, "the next evaluation")
        assert done["verdict"] == "scored"

        stop_process(worker, 60)
        assert worker.returncode == 0
        code, line = _check(stack)
        assert code == 1
        assert "no worker runs here" in line
