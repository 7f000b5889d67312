"""Several processes on one SQLite file, as ``lbd serve --api-processes N`` runs them: writers of
different processes queue on the writer lock (no "database is locked", nothing lost), the WAL is
checkpointed off the commit path, and API processes wake the supervisor's executor with
datagrams."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
from sqlalchemy import text

from server.db.engine import Checkpointer, Database
from server.queue.wakeup import WakeupDispatcher, WakeupListener, decode, encode, socket_address
from tests.support.dispatch import RecordingDispatcher

WRITER = """
import sys
from sqlalchemy import text
from server.db.engine import Database
db = Database(sys.argv[1])
for _ in range(int(sys.argv[2])):
    with db.write() as session:
        n = session.execute(text("SELECT n FROM counter")).scalar_one()
        session.execute(text("UPDATE counter SET n = :n"), {"n": n + 1})
db.dispose()
"""


def test_writers_of_several_processes_queue_and_lose_nothing(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    db = Database(url)
    with db.write() as session:
        session.execute(text("CREATE TABLE counter (n INTEGER)"))
        session.execute(text("INSERT INTO counter VALUES (0)"))
    procs = [
        subprocess.Popen([sys.executable, "-c", WRITER, url, "300"], stderr=subprocess.PIPE)
        for _ in range(3)
    ]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err.decode()
    with db.read() as session:  # a read-modify-write lost to a race would show here
        assert session.execute(text("SELECT n FROM counter")).scalar_one() == 900
    assert (tmp_path / "db.sqlite3-writelock").exists()
    db.dispose()


def test_commits_leave_the_wal_to_the_checkpointer(tmp_path: Path) -> None:
    path = tmp_path / "db.sqlite3"
    db = Database(f"sqlite:///{path}")
    with db.write() as session:
        session.execute(text("CREATE TABLE t (x BLOB)"))
    for _ in range(50):  # 2.5 MB, far below the automatic checkpoint's threshold
        with db.write() as session:
            session.execute(text("INSERT INTO t VALUES (randomblob(50000))"))
    before = path.stat().st_size
    assert before < 1_000_000  # nothing was copied into the database file during the commits
    checkpointer = Checkpointer(db, interval=0.05).start()
    try:
        deadline = time.monotonic() + 20
        while path.stat().st_size < 2_500_000 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert path.stat().st_size >= 2_500_000  # the checkpointer copied the WAL in
    finally:
        checkpointer.stop()
        db.dispose()


def test_wakeups_reach_the_supervisor(tmp_path: Path) -> None:
    assert decode(encode([1, 2, 3], "robo")[0]) == ([1, 2, 3], "robo")
    assert decode(encode([7], None)[0]) == ([7], None)
    assert len(encode(list(range(12_000)), "chem")) == 3  # large batches are split
    address = socket_address(tmp_path)
    assert address == socket_address(tmp_path / ".")  # the same deployment, the same address
    assert address != socket_address(tmp_path / "other")
    target = RecordingDispatcher()
    listener = WakeupListener(address, target).start()
    sender = WakeupDispatcher(address)
    try:
        sender.dispatch([11, 12], "chem")
        sender.dispatch([13], None)
        deadline = time.monotonic() + 10
        while len(target.dispatched) < 3 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert target.dispatched == [11, 12, 13]
        assert target.tracks == ["chem", "chem", None]
        with pytest.raises(OSError, match="in use"):
            WakeupListener(address, target)  # one supervisor per data directory
    finally:
        sender.close()
        listener.stop()
    WakeupDispatcher(address).dispatch([1], "chem")  # nobody listens: silently dropped
