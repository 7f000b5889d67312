"""``lbd serve``: the API and pages on uvicorn, with embedded worker processes and the janitor.

Before serving it migrates the database, loads the bundled competition, creates the first
organizer (printing its token once), and says how ROBO controllers will run here: in Docker, or,
without a Docker engine, not at all unless the organizer allowed the local runner. Settings it
cannot use (a ROBO limit that makes no sense, an unreadable ``LBD_RUNNER_ALLOWLIST``) stop it
with exit status 2, each named; a ROBO limit above the sandbox's server cap is lowered, with a
warning.

With ``--api-processes N`` (N > 1) uvicorn runs N HTTP processes (:mod:`server.api_process`)
while this process supervises them and keeps what must exist once: the embedded executor, the
janitor, and the wake-up listener that carries the API processes' dispatches to the executor.
"""

from __future__ import annotations

import gc
import os
from pathlib import Path
from typing import Any

import click

#: command-line option -> the LBD_* variable API processes read it from
_ENV = {
    "host": "LBD_HOST",
    "port": "LBD_PORT",
    "workers": "LBD_WORKERS",
    "database_url": "LBD_DATABASE_URL",
    "data_dir": "LBD_DATA_DIR",
    "allow_local_runner": "LBD_ALLOW_LOCAL_RUNNER",
    "api_processes": "LBD_API_PROCESSES",
}


@click.command()
@click.option("--host", default=None, help="interface to listen on [LBD_HOST, 127.0.0.1]")
@click.option("--port", type=int, default=None, help="port [LBD_PORT, 8000]")
@click.option(
    "--workers", type=int, default=None, help="embedded worker processes [LBD_WORKERS, 1]"
)
@click.option(
    "--api-processes",
    type=int,
    default=None,
    help="HTTP processes; the executor and janitor stay in this one [LBD_API_PROCESSES, 1]",
)
@click.option("--database-url", default=None, help="SQLAlchemy URL [LBD_DATABASE_URL, SQLite]")
@click.option("--data-dir", type=click.Path(path_type=Path), default=None, help="[LBD_DATA_DIR]")
@click.option(
    "--allow-local-runner",
    is_flag=True,
    default=None,
    help="without Docker, run ROBO controllers as plain processes: NO isolation, trusted code only",
)
@click.option("--log-level", default="info", show_default=True)
def serve(
    host: str | None,
    port: int | None,
    workers: int | None,
    api_processes: int | None,
    database_url: str | None,
    data_dir: Path | None,
    allow_local_runner: bool | None,
    log_level: str,
) -> None:
    """Run the evaluation server (API, pages, workers) on embedded defaults."""
    import uvicorn

    from server import http_protocol
    from server.app import create_app
    from server.bootstrap import first_organizer, load_competition, open_database
    from server.cli.startup import configure_logging, settings_or_refuse
    from server.db.engine import Checkpointer
    from server.queue.capabilities import detect
    from server.queue.celery_dispatch import CeleryDispatcher
    from server.queue.dispatch import Dispatcher, NullDispatcher
    from server.queue.embedded import EmbeddedExecutor
    from server.queue.janitor_loop import JanitorLoop
    from server.queue.wakeup import WakeupListener, socket_address
    from server.settings import QueueMode

    configure_logging(log_level)
    overrides: dict[str, Any] = {
        "host": host,
        "port": port,
        "workers": workers,
        "api_processes": api_processes,
        "database_url": database_url,
        "data_dir": data_dir.resolve() if data_dir is not None else None,
        "allow_local_runner": allow_local_runner,
    }
    settings = settings_or_refuse("serve", **overrides)
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    db = open_database(settings)
    if settings.load_competition:
        competition = load_competition(db, settings)
        click.echo(
            f"competition {competition.slug} loaded (bundle {competition.bundle_checksum[:12]})",
            err=True,
        )
    if settings.create_organizer:
        with db.write() as session:
            token = first_organizer(session)
        if token:
            click.echo(
                f"created organizer 'organizer'; its API token, shown only this once: {token}"
            )
    caps = detect(settings)
    if settings.queue is QueueMode.CELERY:
        click.echo(
            "ROBO isolation is the workers' (lbd worker): each says at start whether it takes "
            "ROBO, and every ROBO upload is told when no worker with Docker is alive",
            err=True,
        )
    elif caps.robo_runner == "docker":
        click.echo("ROBO controllers run in Docker containers (isolated)", err=True)
    else:
        click.echo(f"WARNING: {caps.robo_problem}", err=True)
    executor = None
    celery = None
    dispatcher: Dispatcher
    if settings.queue is QueueMode.EMBEDDED:
        executor = EmbeddedExecutor(settings, db, caps)
        executor.start()
        dispatcher = executor if executor.n_workers else NullDispatcher()
        click.echo(f"{executor.n_workers} embedded worker process(es) started", err=True)
    else:
        celery = CeleryDispatcher(settings, db).start()
        dispatcher = celery
        click.echo("queue mode celery: evaluations go to `lbd worker` processes", err=True)
    janitor = JanitorLoop(settings, db, dispatcher)
    janitor.start()
    checkpointer = Checkpointer(db).start()
    wakeups = None
    try:
        if settings.api_processes > 1:
            if executor is not None:
                try:
                    wakeups = WakeupListener(socket_address(settings.data_dir), dispatcher).start()
                except OSError as exc:
                    raise click.ClickException(
                        f"another lbd serve already runs on {settings.data_dir} ({exc})"
                    ) from None
            for name, variable in _ENV.items():  # what the API processes read their settings from
                value = overrides.get(name)
                if value is not None:
                    os.environ[variable] = (
                        str(value).lower() if isinstance(value, bool) else str(value)
                    )
            os.environ["LBD_DATA_DIR"] = str(settings.data_dir.resolve())
            click.echo(
                f"serving on http://{settings.host}:{settings.port} "
                f"with {settings.api_processes} API processes",
                err=True,
            )
            uvicorn.run(
                "server.api_process:create_app_from_env",
                factory=True,
                host=settings.host,
                port=settings.port,
                workers=settings.api_processes,
                log_level=log_level,
                access_log=False,
                **http_protocol.uvicorn_options(settings),
            )
        else:
            app = create_app(settings, database=db, dispatcher=dispatcher)
            gc.freeze()  # start-up objects leave the collector's generations (cheaper GC passes)
            click.echo(f"serving on http://{settings.host}:{settings.port}", err=True)
            http_protocol.configure(settings)
            uvicorn.run(
                app,
                host=settings.host,
                port=settings.port,
                log_level=log_level,
                access_log=False,
                **http_protocol.uvicorn_options(settings),
            )
    finally:
        if wakeups is not None:
            wakeups.stop()
        janitor.stop()
        checkpointer.stop()
        if executor is not None:
            executor.stop()
        if celery is not None:
            celery.stop()
        db.dispose()
