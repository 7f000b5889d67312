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
"""

from __future__ import annotations

import logging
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
def worker(
    tracks: str | None,
    database_url: str | None,
    redis_url: str | None,
    data_dir: Path | None,
    drain_seconds: float | None,
    allow_local_runner: bool | None,
    log_level: str,
) -> None:
    """Run one evaluation worker of the Celery queue (LBD_QUEUE=celery)."""
    from server.queue.celery_worker import CeleryWorker, WorkerSetupError
    from server.settings import QueueMode, SettingsError, load_settings

    logging.basicConfig(
        level=log_level.upper(), format="%(asctime)s %(levelname)s %(name)s %(message)s"
    )
    overrides: dict[str, Any] = {
        "database_url": database_url,
        "redis_url": redis_url,
        "data_dir": data_dir,
        "drain_seconds": drain_seconds,
        "allow_local_runner": allow_local_runner,
    }
    try:
        settings = load_settings(**{k: v for k, v in overrides.items() if v is not None})
    except SettingsError as exc:
        click.echo(f"lbd worker: refusing to start:\n{exc}", err=True)
        sys.exit(2)
    for warning in settings.robo_limit_warnings():
        click.echo(f"WARNING: {warning}", err=True)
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
    process.run(loglevel=log_level.upper())
