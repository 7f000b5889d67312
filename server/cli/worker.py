"""``lbd worker``: a Celery worker for ``LBD_QUEUE=celery``, on any machine that reaches the
database, Redis and (for ROBO) a Docker engine.

It evaluates one submission at a time (run several processes or machines to scale; ``LBD_ROBO_JOBS``
parallelises the episodes of one ROBO evaluation) and takes the queues of the tracks it can
evaluate: CHEM always, ROBO only with an isolated runner or the explicitly allowed local runner.

Stopping: SIGTERM (``docker stop``) drains -- the current evaluation may finish within
``LBD_DRAIN_SECONDS``, else it is handed back to the queue, uncounted, and dispatched again;
SIGQUIT hands it back at once. Exit status: 0 after a clean shutdown, 2 when the worker cannot
start as configured (a refused setting, schema not migrated, a track it cannot take), 1 on
other errors.

Health: ``lbd worker --check``, run beside a worker with the same settings (the compose
healthcheck does), prints one line and exits 0 when that worker is alive and able to work, 1 when
not (:mod:`server.queue.health`): it reads the worker's state file and its heartbeat row.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click


@click.command()
@click.option(
    "--tracks",
    default=None,
    help="comma-separated tracks to take, e.g. chem [LBD_WORKER_TRACKS, auto: all it can run]",
)
@click.option("--database-url", default=None, help="SQLAlchemy URL [LBD_DATABASE_URL]")
@click.option("--redis-url", default=None, help="Celery broker [LBD_REDIS_URL]")
@click.option(
    "--data-dir",
    type=click.Path(path_type=Path),
    default=None,
    help="local cache of submission files [LBD_DATA_DIR]",
)
@click.option(
    "--drain-seconds",
    type=float,
    default=None,
    help="on SIGTERM, let the current evaluation run this long before handing it back "
    "[LBD_DRAIN_SECONDS, 30]",
)
@click.option(
    "--allow-local-runner",
    is_flag=True,
    default=None,
    help="without Docker, run ROBO controllers as plain processes: NO isolation, trusted code only",
)
@click.option("--log-level", default="info", show_default=True)
@click.option(
    "--check",
    is_flag=True,
    help="do not run a worker: say whether the one started here with these settings is alive "
    "and able to work (process, database, heartbeat, Celery consumer, Docker engine); prints "
    "one line, exits 0 if so, 1 if not",
)
@click.option(
    "--state-file",
    type=click.Path(path_type=Path),
    default=None,
    help="where the worker records its id and its consumer's state, which --check reads "
    "[<data dir>/workers/<host name>.json; give each of several workers on one host its own]",
)
def worker(
    tracks: str | None,
    database_url: str | None,
    redis_url: str | None,
    data_dir: Path | None,
    drain_seconds: float | None,
    allow_local_runner: bool | None,
    log_level: str,
    check: bool,
    state_file: Path | None,
) -> None:
    """Run one evaluation worker of the Celery queue (LBD_QUEUE=celery).

    With --check, probe the worker running here instead (the compose healthcheck).
    """
    if check:
        sys.exit(_check(tracks, database_url, data_dir, state_file))
    from server.cli.startup import configure_logging, settings_or_refuse
    from server.queue.celery_worker import CeleryWorker, WorkerSetupError
    from server.settings import QueueMode

    configure_logging(log_level)
    overrides: dict[str, Any] = {
        "database_url": database_url,
        "redis_url": redis_url,
        "data_dir": data_dir,
        "drain_seconds": drain_seconds,
        "allow_local_runner": allow_local_runner,
    }
    settings = settings_or_refuse("worker", **overrides)
    if settings.queue is not QueueMode.CELERY:
        click.echo(
            "note: LBD_QUEUE is not 'celery' here; `lbd serve` sends this worker work only "
            "when it runs with LBD_QUEUE=celery",
            err=True,
        )
    try:
        process = CeleryWorker(settings, tracks=tracks)
    except WorkerSetupError as exc:
        click.echo(f"lbd worker: {exc}", err=True)
        sys.exit(2)
    if process.capabilities.robo_runner == "local":
        click.echo(f"WARNING: {process.capabilities.robo_problem}", err=True)
    elif "robo" not in process.tracks:
        click.echo(f"not taking ROBO: {process.capabilities.robo_problem}", err=True)
    click.echo(
        f"worker {process.worker.worker_id} taking {', '.join(process.tracks)} "
        f"from {settings.redis_url.rsplit('@', 1)[-1]}",
        err=True,
    )
    from server.queue.health import StateReporter, default_state_file

    reporter = StateReporter(
        state_file or default_state_file(settings.data_dir),
        process.worker.worker_id,
        interval=settings.heartbeat_seconds,
    )
    problem = reporter.start(process.app)
    if problem is not None:
        click.echo(f"WARNING: {problem}", err=True)
    try:
        process.run(loglevel=log_level.upper())
    finally:
        reporter.close()


def _check(
    tracks: str | None, database_url: str | None, data_dir: Path | None, state_file: Path | None
) -> int:
    """``lbd worker --check``: one line on stdout, the exit status of a healthcheck."""
    from server.queue.health import default_state_file, probe
    from server.settings import SettingsError, load_settings

    overrides = {"database_url": database_url, "data_dir": data_dir}
    try:
        settings = load_settings(**overrides)
    except SettingsError as exc:
        click.echo(f"unhealthy: settings refused: {'; '.join(str(exc).splitlines())}")
        return 1
    health = probe(settings, state_file or default_state_file(settings.data_dir), tracks=tracks)
    click.echo(f"{'healthy' if health.ok else 'unhealthy'}: {health.reason}")
    return 0 if health.ok else 1
