"""``lbd worker --check`` (server.queue.health): its decisions against a real database.

A worker registered by the real :class:`Worker` (its row, its heartbeat) and a state file
written by the real :class:`StateReporter`; only the clock of the row is moved (by an UPDATE)
to make a heartbeat old, and the Docker engine is looked at through the probe's parameter.
Each case says healthy or not, and why, through the command line too (exit 0 or 1, one line).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from datetime import timedelta
from pathlib import Path

import pytest
from click.testing import CliRunner
from service_stack import free_port
from sqlalchemy import update

from server.cli.worker import worker as worker_command
from server.db.base import utcnow
from server.db.engine import Database
from server.db.models import WorkerRecord
from server.queue.capabilities import Capabilities
from server.queue.celery_app import make_celery
from server.queue.health import (
    ConsumerState,
    StateReporter,
    WorkerState,
    default_state_file,
    probe,
    read_state,
    stale_after,
    write_state,
)
from server.queue.worker import Worker
from server.settings import Settings

CHEM_ONLY = Capabilities(robo_runner=None, robo_problem="tests: no runner")
DOCKER = Capabilities(robo_runner="docker", robo_problem=None)


@pytest.fixture
def state_file(tmp_path: Path) -> Path:
    return tmp_path / "state" / "worker.json"


@pytest.fixture
def registered(db: Database, settings: Settings) -> Worker:
    """This process as a registered worker (id host:pid), its heartbeat just written."""
    worker = Worker(db, settings, CHEM_ONLY)
    worker.register()
    return worker


def _report(path: Path, worker: Worker, consumer: ConsumerState) -> StateReporter:
    reporter = StateReporter(path, worker.worker_id, interval=worker.settings.heartbeat_seconds)
    reporter.report(consumer)
    return reporter


def _age_heartbeat(db: Database, worker_id: str, seconds: float) -> None:
    with db.write() as session:
        session.execute(
            update(WorkerRecord)
            .where(WorkerRecord.id == worker_id)
            .values(heartbeat_at=utcnow() - timedelta(seconds=seconds))
        )


def _cli(settings: Settings, state_file: Path, *args: str) -> tuple[int, str]:
    result = CliRunner().invoke(
        worker_command,
        [
            "--check",
            "--database-url",
            settings.resolved_database_url(),
            "--state-file",
            str(state_file),
            *args,
        ],
        env={
            "LBD_HEARTBEAT_SECONDS": str(settings.heartbeat_seconds),
            "LBD_RUNNER": settings.runner,
        },
    )
    return result.exit_code, result.output


def test_a_fresh_heartbeat_is_healthy(
    settings: Settings, registered: Worker, state_file: Path
) -> None:
    _report(state_file, registered, ConsumerState.CONSUMING)
    health = probe(settings, state_file)
    assert health.ok, health.reason
    assert registered.worker_id in health.reason
    assert "idle, consuming" in health.reason
    code, output = _cli(settings, state_file)
    assert (code, output.count("\n")) == (0, 1), output
    assert output.startswith("healthy: ")


def test_a_stale_heartbeat_is_not(
    settings: Settings, db: Database, registered: Worker, state_file: Path
) -> None:
    _report(state_file, registered, ConsumerState.CONSUMING)
    limit = stale_after(settings)
    _age_heartbeat(db, registered.worker_id, limit - 1)
    assert probe(settings, state_file).ok  # a few intervals late is still alive
    _age_heartbeat(db, registered.worker_id, limit + 1)
    health = probe(settings, state_file)
    assert not health.ok
    assert "last heartbeat" in health.reason
    registered.beat()  # the worker reaches the database again
    assert probe(settings, state_file).ok
    _age_heartbeat(db, registered.worker_id, limit + 1)
    code, output = _cli(settings, state_file)
    assert code == 1
    assert output.startswith("unhealthy: ")
    assert "last heartbeat" in output


def test_an_unknown_worker_is_not(settings: Settings, db: Database, state_file: Path) -> None:
    write_state(
        state_file, WorkerState("elsewhere:1", os.getpid(), ConsumerState.CONSUMING, utcnow())
    )
    health = probe(settings, state_file)
    assert not health.ok
    assert "unknown to the database" in health.reason
    assert _cli(settings, state_file)[0] == 1


def test_a_stopped_worker_is_not(settings: Settings, registered: Worker, state_file: Path) -> None:
    _report(state_file, registered, ConsumerState.CONSUMING)
    registered.unregister()
    health = probe(settings, state_file)
    assert not health.ok
    assert "stopped at" in health.reason


@pytest.mark.parametrize("where", ["postgres port nobody listens on", "missing sqlite file"])
def test_an_unreachable_database_is_not_healthy(
    where: str, tmp_path: Path, state_file: Path
) -> None:
    if where.startswith("postgres"):
        url = f"postgresql+psycopg://lbd:secret@127.0.0.1:{free_port()}/lbd"
    else:
        url = f"sqlite:///{tmp_path / 'gone' / 'lbd.sqlite3'}"
    settings = Settings(database_url=url, data_dir=tmp_path / "data")
    write_state(state_file, WorkerState("w:1", os.getpid(), ConsumerState.CONSUMING, utcnow()))
    health = probe(settings, state_file)
    assert not health.ok
    assert "database unreachable" in health.reason
    assert not (tmp_path / "gone").exists()  # the probe created no database
    code, output = _cli(settings, state_file)
    assert code == 1
    assert "database unreachable" in output


def test_no_state_or_a_dead_process_is_not_healthy(
    settings: Settings, registered: Worker, state_file: Path
) -> None:
    health = probe(settings, state_file)
    assert not health.ok
    assert "no worker runs here" in health.reason
    state_file.parent.mkdir(parents=True)
    state_file.write_text("{not json")
    health = probe(settings, state_file)
    assert not health.ok
    assert "unreadable state" in health.reason

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    pid = int(gone.stdout)
    write_state(
        state_file, WorkerState(registered.worker_id, pid, ConsumerState.CONSUMING, utcnow())
    )
    health = probe(settings, state_file)
    assert not health.ok
    assert f"process {pid} is gone" in health.reason


@pytest.mark.parametrize(
    ("consumer", "why"),
    [
        (ConsumerState.STARTING, "not connected to the broker yet"),
        (ConsumerState.DISCONNECTED, "lost the broker"),
        (ConsumerState.STALLED, "takes no messages"),
        (ConsumerState.STOPPED, "stopped"),
    ],
)
def test_an_idle_worker_whose_consumer_cannot_take_messages_is_not_healthy(
    consumer: ConsumerState,
    why: str,
    settings: Settings,
    db: Database,
    registered: Worker,
    state_file: Path,
) -> None:
    _report(state_file, registered, consumer)
    health = probe(settings, state_file)
    assert not health.ok
    assert why in health.reason
    # evaluating (the solo pool's task blocks the consumer's loop, or the database fallback
    # runs while the consumer is stuck): the worker is working, so healthy
    with db.write() as session:
        session.execute(
            update(WorkerRecord)
            .where(WorkerRecord.id == registered.worker_id)
            .values(current_evaluation_id=7)
        )
    health = probe(settings, state_file)
    assert health.ok, health.reason
    assert "evaluating 7" in health.reason


def test_a_consumer_that_stopped_reporting_is_not_healthy(
    settings: Settings, registered: Worker, state_file: Path
) -> None:
    limit = stale_after(settings)
    old = utcnow() - timedelta(seconds=limit + 1)
    write_state(
        state_file, WorkerState(registered.worker_id, os.getpid(), ConsumerState.CONSUMING, old)
    )
    health = probe(settings, state_file)
    assert not health.ok
    assert "Celery consumer silent" in health.reason
    _report(state_file, registered, ConsumerState.CONSUMING)
    assert probe(settings, state_file).ok


def test_docker_workers_need_the_engine(
    settings: Settings, db: Database, state_file: Path, tmp_path: Path
) -> None:
    robo = Worker(db, settings, DOCKER, worker_id="robo-worker:1")
    robo.register()
    write_state(
        state_file, WorkerState(robo.worker_id, os.getpid(), ConsumerState.CONSUMING, utcnow())
    )
    assert probe(settings, state_file, engine_problem=lambda: None).ok
    health = probe(settings, state_file, engine_problem=lambda: "no Docker engine answers (x)")
    assert not health.ok
    assert "takes ROBO but no Docker engine answers" in health.reason

    # told to use Docker (LBD_RUNNER=docker) yet taking only CHEM: it found no engine at start
    chem = Worker(db, settings, CHEM_ONLY, worker_id="chem-worker:1")
    chem.register()
    write_state(
        state_file, WorkerState(chem.worker_id, os.getpid(), ConsumerState.CONSUMING, utcnow())
    )
    docker_settings = settings.model_copy(update={"runner": "docker"})
    health = probe(docker_settings, state_file)
    assert not health.ok
    assert "not taking ROBO: tests: no runner" in health.reason
    assert probe(docker_settings, state_file, tracks="chem").ok  # CHEM only, as configured
    assert probe(settings, state_file).ok  # runner auto: CHEM only is what it can do


def test_the_reporter_removes_only_its_own_state(
    settings: Settings, registered: Worker, state_file: Path
) -> None:
    reporter = _report(state_file, registered, ConsumerState.CONSUMING)
    reporter.close()
    assert not state_file.exists()
    reporter.report(ConsumerState.CONSUMING)
    _report(state_file, Worker(registered.db, settings, CHEM_ONLY, worker_id="next:2"),
            ConsumerState.STARTING)  # fmt: skip
    reporter.close()  # another worker took the file over: it stays
    assert state_file.exists()
    default = default_state_file(settings.data_dir)  # one per host name (= per container)
    assert default == settings.data_dir / "workers" / f"{socket.gethostname()}.json"


def test_a_worker_leaves_a_state_file_held_by_another_running_worker_alone(
    settings: Settings, registered: Worker, state_file: Path
) -> None:
    app = make_celery(settings)
    other = subprocess.Popen(
        [sys.executable, "-c", "import time; print(flush=True); time.sleep(60)", "worker"],
        stdout=subprocess.PIPE,
    )
    try:
        assert other.stdout is not None
        other.stdout.readline()  # it runs (exec'd, its command line is its own)
        held = WorkerState("other:1", other.pid, ConsumerState.CONSUMING, utcnow())
        write_state(state_file, held)
        reporter = StateReporter(state_file, registered.worker_id, interval=1.0)
        problem = reporter.start(app)
        assert problem is not None
        assert "belongs to worker other:1" in problem
        assert read_state(state_file) == held
        reporter.close()
        assert read_state(state_file) == held
    finally:
        other.kill()
        other.wait()
    # its holder is gone: the file is taken over, and the consumer step reports into it
    assert reporter.start(app) is None
    assert read_state(state_file).worker_id == registered.worker_id
    assert read_state(state_file).consumer is ConsumerState.STARTING
    assert any(step.__name__ == "ReportState" for step in app.steps["consumer"])
    app.close()
