"""Is this ``lbd worker`` alive and able to work? The probe behind ``lbd worker --check`` (the
compose ``worker`` healthcheck), and the small state file it reads.

A worker knows itself by its id (``host:pid``, :func:`server.queue.worker.default_worker_id`),
which a probe started beside it (the container's healthcheck, ``docker exec``) cannot guess. So
``lbd worker`` keeps a state file (default ``<data_dir>/workers/<host name>.json``, one per
container; give each of several workers on one plain host its own ``--state-file``): its id, its
pid, and what its Celery consumer last said of itself, rewritten from the consumer's own event
loop every heartbeat interval. Its heartbeat thread beats whatever the consumer does, so the
database row alone would call a worker whose consumer is dead healthy.

The probe answers healthy only when all of these hold, and otherwise names the first that fails:

* the state file names a process that still runs here;
* the database answers and holds the worker's row, not stopped, with a heartbeat younger than
  :func:`stale_after` (3 heartbeat intervals + 5 s): the worker reaches the database;
* its Celery consumer reported "consuming" within that age: connected to Redis, its loop
  running, and able to take a message -- not idle with an unacknowledged message on its channel,
  the state a lost acknowledgement during a Redis outage leaves it in for good (Celery 5.7, see
  :mod:`server.queue.celery_worker`). A worker evaluating (its row says so) is healthy whatever
  its consumer says: the solo pool runs the task in the consumer's loop, which is silent then;
* a worker that runs ROBO controllers on Docker reaches the engine (``/_ping``), and a worker
  configured for Docker (``LBD_RUNNER=docker``, ROBO among its tracks) does take ROBO.

Cheap by construction: one new database connection and one primary-key read, one engine ping
for a Docker worker, no Celery import; a fresh process each time, so nothing is cached.
"""

from __future__ import annotations

import json
import logging
import os
import socket
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any

from server.db.base import utcnow
from server.settings import Settings

if TYPE_CHECKING:
    from celery import Celery

log = logging.getLogger(__name__)

#: seconds the probe waits for the database to accept a connection
CONNECT_TIMEOUT_SECONDS = 3


class ConsumerState(StrEnum):
    """What the Celery consumer of a worker last said of itself."""

    STARTING = "starting"  # lbd worker is up; the consumer has not connected to the broker yet
    CONSUMING = "consuming"  # connected, its loop running, able to take a message
    STALLED = "stalled"  # idle, yet its channel holds an unacknowledged message: takes no more
    DISCONNECTED = "disconnected"  # lost the broker, reconnecting
    STOPPED = "stopped"  # shutting down


#: why each state other than CONSUMING means the worker takes no message
_NOT_CONSUMING = {
    ConsumerState.STARTING: "not connected to the broker yet",
    ConsumerState.STALLED: "takes no messages (an acknowledgement was lost while the broker was "
    "down); it evaluates only rows left queued past two dispatch timeouts: restart it",
    ConsumerState.DISCONNECTED: "lost the broker, reconnecting",
    ConsumerState.STOPPED: "stopped",
}


@dataclass(frozen=True)
class WorkerState:
    """The content of a worker's state file."""

    worker_id: str
    pid: int
    consumer: ConsumerState
    at: datetime  # when the consumer said so

    def to_json(self) -> str:
        return json.dumps(
            {
                "worker_id": self.worker_id,
                "pid": self.pid,
                "consumer": self.consumer.value,
                "at": self.at.isoformat(),
            }
        )

    @classmethod
    def from_json(cls, text: str) -> WorkerState:
        data = json.loads(text)
        at = datetime.fromisoformat(data["at"])
        if at.tzinfo is None:
            raise ValueError("'at' has no time zone")
        return cls(str(data["worker_id"]), int(data["pid"]), ConsumerState(data["consumer"]), at)


def default_state_file(data_dir: Path) -> Path:
    """Where a worker on this host keeps its state unless told otherwise: one file per host
    name, which is unique per container."""
    return data_dir / "workers" / f"{socket.gethostname()}.json"


def write_state(path: Path, state: WorkerState) -> None:
    """Replace ``path`` atomically: a probe reads either the old state or the new one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(state.to_json(), encoding="utf-8")
    os.replace(tmp, path)


def read_state(path: Path) -> WorkerState:
    """The state in ``path``; OSError when there is none, ValueError when it is garbled."""
    text = path.read_text(encoding="utf-8")
    try:
        return WorkerState.from_json(text)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"unreadable state ({type(exc).__name__}: {exc})") from None


def stale_after(settings: Settings) -> float:
    """Age in seconds past which a heartbeat or a consumer report counts as missing: three
    intervals, plus slack for a loaded host."""
    return 3 * settings.heartbeat_seconds + 5.0


# ------------------------------------------------------------------------------ the worker's side


class StateReporter:
    """Keeps one worker's state file: written at start, by its Celery consumer every
    ``interval`` seconds while the consumer's loop runs, removed at exit."""

    def __init__(self, path: Path, worker_id: str, *, interval: float) -> None:
        self.path = path
        self.worker_id = worker_id
        self.interval = interval

    def report(self, consumer: ConsumerState) -> None:
        try:
            write_state(self.path, WorkerState(self.worker_id, os.getpid(), consumer, utcnow()))
        except OSError:
            log.exception("cannot write the worker state file %s", self.path)

    def start(self, app: Celery) -> str | None:
        """Claim the file and report from ``app``'s consumer (call before the app's worker is
        created); or, when another running worker holds the file, leave it alone and say so
        (two workers reporting into one file would take turns, and the probe would follow
        whichever wrote last)."""
        try:
            holder: WorkerState | None = read_state(self.path)
        except (OSError, ValueError):
            holder = None
        if (
            holder is not None
            and holder.worker_id != self.worker_id
            and holder.pid != os.getpid()
            and _is_running_worker(holder.pid)
        ):
            return (
                f"the state file {self.path} belongs to worker {holder.worker_id}, which runs: "
                "`lbd worker --check` cannot see this worker; give it its own --state-file"
            )
        self.install(app)
        self.report(ConsumerState.STARTING)
        return None

    def install(self, app: Celery) -> None:
        """Add the consumer step that reports; call before the app's worker is created."""
        from celery import bootsteps
        from celery.worker import state as worker_state

        reporter = self

        class ReportState(bootsteps.StartStopStep):  # type: ignore[misc]
            """Reports from the consumer's event loop: a dead or blocked loop stops reporting."""

            requires = ("celery.worker.consumer.tasks:Tasks",)

            def __init__(self, parent: Any, **kwargs: Any) -> None:
                super().__init__(parent, **kwargs)
                self.timer_ref: Any = None

            def start(self, consumer: Any) -> None:
                reporter.report(assess(consumer))
                self.timer_ref = consumer.timer.call_repeatedly(
                    reporter.interval, lambda: reporter.report(assess(consumer)), priority=10
                )

            def stop(self, consumer: Any) -> None:  # also before each reconnection
                self._cancel()
                reporter.report(ConsumerState.DISCONNECTED)

            def shutdown(self, consumer: Any) -> None:
                self._cancel()
                reporter.report(ConsumerState.STOPPED)

            def _cancel(self) -> None:
                if self.timer_ref is not None:
                    self.timer_ref.cancel()
                    self.timer_ref = None

        def assess(consumer: Any) -> ConsumerState:
            """Consuming, unless idle while the channel refuses a message: the broker's QoS
            still counts a delivery no task is running (its acknowledgement was lost)."""
            idle = not worker_state.active_requests and not worker_state.reserved_requests
            qos = getattr(getattr(consumer.task_consumer, "channel", None), "qos", None)
            can_consume = getattr(qos, "can_consume", None)
            if idle and callable(can_consume) and not can_consume():
                return ConsumerState.STALLED
            return ConsumerState.CONSUMING

        app.steps["consumer"].add(ReportState)

    def close(self) -> None:
        """Remove the state file at exit, if it is still this worker's."""
        try:
            if read_state(self.path).worker_id == self.worker_id:
                self.path.unlink()
        except (OSError, ValueError):
            pass


# ------------------------------------------------------------------------------ the probe


@dataclass(frozen=True)
class Health:
    ok: bool
    reason: str  # one line


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: it exists
        return True
    return True


def _is_running_worker(pid: int) -> bool:
    """Is ``pid`` a running ``lbd worker`` (not a process that reused a dead worker's pid)?"""
    if not _pid_alive(pid):
        return False
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:  # no /proc here: trust the pid
        return True
    return b"worker" in argv and b"--check" not in argv


def _engine_problem() -> str | None:
    from server.queue.capabilities import docker_engine_problem

    return docker_engine_problem()


def _read_row(url: str, worker_id: str) -> Any:
    """The worker's row (or None) over a fresh connection; SQLAlchemyError or OSError when the
    database cannot be read."""
    from sqlalchemy import create_engine
    from sqlalchemy.engine import make_url
    from sqlalchemy.orm import Session
    from sqlalchemy.pool import NullPool

    from server.db.models import WorkerRecord

    parsed = make_url(url)
    connect_args: dict[str, Any] = {}
    if parsed.get_backend_name() == "sqlite":
        database = parsed.database or ":memory:"
        if database != ":memory:" and not Path(database).is_file():
            raise FileNotFoundError(f"no database file {database}")  # connecting would create it
    elif parsed.get_backend_name() == "postgresql":
        connect_args["connect_timeout"] = CONNECT_TIMEOUT_SECONDS
    engine = create_engine(parsed, poolclass=NullPool, connect_args=connect_args)
    try:
        with Session(engine) as session:
            return session.get(WorkerRecord, worker_id)
    finally:
        engine.dispose()


def _wants_robo(tracks: str) -> bool:
    from server.queue.capabilities import requested_tracks

    wanted = requested_tracks(tracks)
    return wanted is None or "robo" in wanted


def probe(
    settings: Settings,
    state_file: Path,
    *,
    tracks: str | None = None,
    now: datetime | None = None,
    pid_alive: Callable[[int], bool] = _pid_alive,
    engine_problem: Callable[[], str | None] = _engine_problem,
) -> Health:
    """Is the worker whose state is in ``state_file`` alive and able to work? (module doc).

    ``tracks``: the worker's ``--tracks``, when given on its command line (else
    ``settings.worker_tracks``); ``pid_alive``, ``engine_problem``: how a process and the Docker
    engine are looked at (the tests look at other ones).
    """
    try:
        state = read_state(state_file)
    except FileNotFoundError:
        return Health(
            False, f"no worker state at {state_file}: no worker runs here with these settings"
        )
    except (OSError, ValueError) as exc:
        return Health(False, f"worker state {state_file}: {exc}")
    who = f"worker {state.worker_id}"
    if not pid_alive(state.pid):
        return Health(False, f"{who}: its process {state.pid} is gone")

    from sqlalchemy.exc import SQLAlchemyError

    try:
        row = _read_row(settings.resolved_database_url(), state.worker_id)
    except (SQLAlchemyError, OSError) as exc:
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return Health(False, f"{who}: database unreachable ({detail})")
    if row is None:
        return Health(False, f"{who}: unknown to the database (not registered yet?)")
    if row.stopped_at is not None:
        return Health(False, f"{who}: stopped at {row.stopped_at.isoformat(timespec='seconds')}")

    now = now or utcnow()
    limit = stale_after(settings)
    beat_age = (now - row.heartbeat_at).total_seconds()
    if beat_age > limit:
        return Health(False, f"{who}: last heartbeat {beat_age:.0f} s ago (limit {limit:.0f} s)")

    if row.current_evaluation_id is not None:
        doing = f"evaluating {row.current_evaluation_id}"
    else:
        if state.consumer is not ConsumerState.CONSUMING:
            return Health(False, f"{who}: Celery consumer {_NOT_CONSUMING[state.consumer]}")
        report_age = (now - state.at).total_seconds()
        if report_age > limit:
            return Health(
                False,
                f"{who}: Celery consumer silent for {report_age:.0f} s (limit {limit:.0f} s): "
                "its loop is blocked or dead",
            )
        doing = "idle, consuming"

    capabilities = row.capabilities or {}
    taken = list(capabilities.get("tracks") or [])
    if capabilities.get("robo_runner") == "docker":
        problem = engine_problem()
        if problem is not None:
            return Health(False, f"{who}: takes ROBO but {problem}")
    elif settings.runner == "docker" and _wants_robo(
        tracks if tracks is not None else settings.worker_tracks
    ):
        return Health(
            False, f"{who}: not taking ROBO: {capabilities.get('robo_problem') or 'unknown'}"
        )
    return Health(
        True,
        f"{who}: {doing}, heartbeat {beat_age:.1f} s ago, takes {', '.join(taken)}",
    )
