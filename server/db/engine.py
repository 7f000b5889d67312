"""Engine and sessions for SQLite (default) and PostgreSQL, with the transaction rules we rely on.

* Read sessions and write sessions come from separate session factories. On PostgreSQL they are
  the same (READ COMMITTED; writers that must serialise take row locks). On SQLite a write session
  starts its transaction with ``BEGIN IMMEDIATE``: it takes the database write lock up front, so
  writers queue (``busy_timeout``) instead of failing with "database is locked" on upgrade, and a
  check-then-write (the quota) is serialised. Reads use plain ``BEGIN`` and, with WAL, never wait.
* pysqlite's own transaction handling is switched off (it would not emit BEGIN before SELECTs),
  following SQLAlchemy's documented recipe for SQLite transactions.
* On SQLite, writers also take a lock before ``BEGIN IMMEDIATE``: a thread lock within the
  process and an ``flock`` on ``<database>-writelock`` across processes (API processes, worker
  processes, ``lbd admin``). SQLite's own busy handler sleeps in growing steps (up to 100 ms)
  and would leave the database idle while dozens of waiting writers sleep; blocked on these
  locks instead, the next writer starts the moment the previous one commits. (A writer that does
  not take them, e.g. the ``sqlite3`` shell, still just meets the busy timeout.)
* SQLite's automatic WAL checkpoint runs inside the commit that crosses its threshold -- while
  that writer still holds the locks above, and including an fsync of the database file. So the
  threshold is raised to a safety net (``WAL_AUTOCHECKPOINT_PAGES``) and ``lbd serve`` runs
  :meth:`Database.checkpoint` (PASSIVE: it never blocks readers or writers) every second from
  a background thread of its supervising process (:class:`Checkpointer`).
"""

from __future__ import annotations

import fcntl
import logging
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, cast

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import Connection, CursorResult, Result, make_url
from sqlalchemy.orm import Session, sessionmaker

from server.db import hooks

log = logging.getLogger(__name__)

WRITE_OPTION = "lbd_write"
#: enough connections for the API's thread pool (40) so that requests rarely wait for one and
#: connections are kept, not opened and closed per request (an overflow connection is closed
#: when returned). PostgreSQL keeps fewer idle (several processes share its max_connections).
POOL = {"pool_size": 40, "max_overflow": 10, "pool_timeout": 30}
#: No pre-ping (a round trip per checkout, three per upload): a connection broken by a server
#: restart fails its one transaction, which rolls back cleanly, and SQLAlchemy then replaces
#: every pooled connection; ``pool_recycle`` retires connections before idle timeouts do.
POSTGRES_POOL = {"pool_size": 10, "max_overflow": 30, "pool_timeout": 30, "pool_recycle": 1800}
#: a commit checkpoints by itself only past this many WAL pages (about 256 MB): the safety net
#: when no Checkpointer runs (``lbd worker`` or ``lbd admin`` alone on a SQLite file)
WAL_AUTOCHECKPOINT_PAGES = 65536
#: after a checkpoint the WAL file is truncated to at most this size
WAL_SIZE_LIMIT_BYTES = 64 * 1024 * 1024


def _install_sqlite_rules(engine: Engine) -> None:
    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None  # we emit BEGIN ourselves
        cursor = dbapi_connection.cursor()
        for pragma in (
            "PRAGMA journal_mode=WAL",
            "PRAGMA synchronous=NORMAL",
            "PRAGMA foreign_keys=ON",
            "PRAGMA busy_timeout=30000",
            f"PRAGMA wal_autocheckpoint={WAL_AUTOCHECKPOINT_PAGES}",
            f"PRAGMA journal_size_limit={WAL_SIZE_LIMIT_BYTES}",
        ):
            cursor.execute(pragma)
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Connection) -> None:
        write = conn.get_execution_options().get(WRITE_OPTION, False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if write else "BEGIN")


def rowcount(result: Result[Any]) -> int:
    """Rows matched by an UPDATE/DELETE executed through a session."""
    return int(cast("CursorResult[Any]", result).rowcount)


def make_engine(url: str, **kwargs: Any) -> Engine:
    """An engine for ``url``; SQLite files get WAL, foreign keys and explicit transactions."""
    parsed = make_url(url)
    if parsed.get_backend_name() == "sqlite":
        in_memory = not parsed.database or parsed.database == ":memory:"
        if not in_memory:
            Path(str(parsed.database)).parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(
            url,
            connect_args={"timeout": 30, "check_same_thread": False},
            **{**({} if in_memory else POOL), **kwargs},  # in memory: a single connection
        )
        _install_sqlite_rules(engine)
        return engine
    return create_engine(url, **{**POSTGRES_POOL, **kwargs})


class WriterLock:
    """Serialises a process's SQLite writers, and (with a lock file) all processes' writers."""

    def __init__(self, lock_file: Path | None) -> None:
        self._thread_lock = threading.RLock()
        self._depth = 0
        self._fd = -1
        if lock_file is not None:
            self._fd = os.open(lock_file, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)

    def __enter__(self) -> None:
        self._thread_lock.acquire()
        if self._depth == 0 and self._fd >= 0:
            try:
                fcntl.flock(self._fd, fcntl.LOCK_EX)
            except BaseException:
                self._thread_lock.release()
                raise
        self._depth += 1

    def __exit__(self, *_: object) -> None:
        self._depth -= 1
        if self._depth == 0 and self._fd >= 0:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
        self._thread_lock.release()

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def _lock_file(url: str) -> Path | None:
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite" or not parsed.database:
        return None
    if parsed.database == ":memory:" or parsed.database.startswith("file:"):
        return None
    return Path(f"{parsed.database}-writelock")


class Database:
    """The engine plus read and write session factories; one per process (never shared across
    fork: the writer lock file descriptor would be shared with it)."""

    def __init__(self, url: str, **engine_kwargs: Any) -> None:
        self.url = url
        self.engine = make_engine(url, **engine_kwargs)
        self.dialect = self.engine.dialect.name
        self.read_sessions = sessionmaker(self.engine, expire_on_commit=False)
        self.write_sessions = sessionmaker(
            self.engine.execution_options(**{WRITE_OPTION: True}), expire_on_commit=False
        )
        hooks.install(self.write_sessions)
        self._write_lock = WriterLock(_lock_file(url)) if self.dialect == "sqlite" else None

    @contextmanager
    def write(self) -> Iterator[Session]:
        """A write transaction: committed when the block ends, rolled back on an exception."""
        if self._write_lock is None:
            with self.write_sessions() as session, session.begin():
                yield session
            return
        with self._write_lock, self.write_sessions() as session, session.begin():
            yield session

    @contextmanager
    def read(self) -> Iterator[Session]:
        """A read-only unit of work (rolled back at the end)."""
        with self.read_sessions() as session:
            yield session

    @contextmanager
    def statements(self) -> Iterator[Connection]:
        """A pooled connection on which every statement is its own transaction.

        PostgreSQL: the driver's autocommit, so a statement costs one round trip (no ``BEGIN``
        before it, no ``COMMIT``/``ROLLBACK`` after); for hot paths that need one read, or
        one statement that does all its writes at once. SQLite: an ordinary connection
        (a read transaction around its statements, rolled back at the end; in-process, so
        nothing to save). Not for several statements that must see or make one consistent
        state: use :meth:`read` or :meth:`write`.
        """
        with self.engine.connect() as conn:
            if self.dialect != "postgresql":
                yield conn
                return
            driver = conn.connection.driver_connection
            assert driver is not None
            driver.autocommit = True  # idle here: the pool rolled back at check-in
            try:
                yield conn
            finally:
                # idle again (autocommit ends every statement), so this is allowed; the
                # connection's own rollback at close is then a no-op without a round trip
                driver.autocommit = False

    def checkpoint(self) -> None:
        """Copy the SQLite WAL into the database file as far as readers allow (no-op elsewhere)."""
        if self.dialect != "sqlite":
            return
        with self.engine.connect() as conn:
            conn.exec_driver_sql("PRAGMA wal_checkpoint(PASSIVE)")

    def dispose(self) -> None:
        self.engine.dispose()
        if self._write_lock is not None:
            self._write_lock.close()


class Checkpointer:
    """Runs :meth:`Database.checkpoint` every ``interval`` seconds in a daemon thread (SQLite)."""

    def __init__(self, db: Database, interval: float = 1.0) -> None:
        self.db = db
        self.interval = interval
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> Checkpointer:
        if self.db.dialect == "sqlite":
            self._thread = threading.Thread(target=self._run, name="lbd-checkpoint", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(self.interval):
            try:
                self.db.checkpoint()
            except Exception:  # the next round, or SQLite's own safety net, will do it
                log.warning("WAL checkpoint failed", exc_info=True)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
