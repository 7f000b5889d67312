"""Throw-away PostgreSQL databases for test sessions and benchmarks: created empty on a server
the caller names, dropped afterwards even when something still holds a connection to it.

``DROP DATABASE ... WITH (FORCE)`` is not enough for an unprivileged role: it fails with
InsufficientPrivilege when a backend of another role (an autovacuum worker) is connected. So the
role's own backends are terminated, and the drop is retried while others leave.
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager

from sqlalchemy import create_engine, text
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import DBAPIError

DROP_ATTEMPTS = 20
DROP_PAUSE_SECONDS = 0.25


@contextmanager
def scratch_database(server_url: str, prefix: str = "lbd_scratch") -> Iterator[str]:
    """The URL of a new, empty database on ``server_url`` (same credentials), dropped on exit."""
    name = f"{prefix}_{uuid.uuid4().hex[:12]}"
    admin = create_engine(server_url, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.execute(text(f'CREATE DATABASE "{name}"'))
        try:
            yield make_url(server_url).set(database=name).render_as_string(hide_password=False)
        finally:
            drop_database(admin, name)
    finally:
        admin.dispose()


def drop_database(admin: Engine, name: str) -> None:
    """Drop ``name``, ending this role's sessions on it first; retried while other roles' sessions
    (autovacuum) keep it busy. The last failure is raised: a database is never silently left."""
    for attempt in range(DROP_ATTEMPTS):
        try:
            with admin.connect() as conn:
                conn.execute(
                    text(
                        "SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                        "WHERE datname = :name AND pid <> pg_backend_pid() "
                        "AND usename = current_user"
                    ),
                    {"name": name},
                )
                conn.execute(text(f'DROP DATABASE IF EXISTS "{name}"'))
            return
        except DBAPIError:
            if attempt == DROP_ATTEMPTS - 1:
                raise
            time.sleep(DROP_PAUSE_SECONDS)
