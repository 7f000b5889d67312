"""API load: sustained CHEM upload rate with no loss, and leaderboard GET latency at 10,000
submissions, against a real ``lbd serve`` (a subprocess) on this machine.

Targets (2-core machine): >= 100 accepted uploads/s; leaderboard p99 < 50 ms at 50 concurrent
clients with 10,000 submissions in the phase.

* **uploads**: ``--clients`` concurrent clients (one user and team each, quota lifted) post
  ``--uploads`` distinct CHEM files (Ajoo's prize winner with one control value changed per
  upload, so every upload is a new blob and a full parse) after a warm-up. The figure is accepted
  uploads per second of wall time. "No loss" is checked in the database afterwards: every 201
  has its submission row, its queued evaluation and its blob; ``lost:`` must be 0. The CPU time
  the API processes spent during those uploads (``/proc``: user + system, of ``lbd serve`` with
  one API process, of its API processes with several), per accepted upload, is
  ``api_cpu_ms_per_upload`` (``server_cpu_ms_per_upload``: every process of the server): a
  figure that other load on the machine hardly changes, unlike the rate.
* **leaderboard**: ``--board-submissions`` scored submissions (``--board-teams`` teams) are
  written straight into the database, then ``--clients`` clients GET the public leaderboard JSON
  ``--board-requests`` times; p50/p99 of the per-request latency.
* **leaderboard misses**: ``--board-misses`` times, one new scored result is recorded into the
  board's phase (as a worker records it, generation bumped) and one client GETs the board: the
  first request after a change, computed by the server (``leaderboard_miss_ms``, median).
  In this process, on the same database, the service's board alone after a new result
  (``board_miss_ms``) and the same board computed the straightforward way
  (``tests.support.board_reference``, the code before it was made fast:
  ``board_reference_ms``), both minima of a few runs.
* **baseline, same run**: the same server started with ``LBD_API_PROCESSES=1`` and
  ``LBD_LEADERBOARD_CACHE=false`` (one API process, every board computed per request), measured
  the same way (fewer requests); ``*_ratio`` lines compare the two.

The load generator is a minimal HTTP/1.1 client on asyncio streams with pre-built requests, so
that it takes as little of the machine's two cores as possible from the server under test.

Run: ``.venv/bin/python bench/api_load.py`` (SQLite) or
``.venv/bin/python bench/api_load.py --database-url postgresql+psycopg://...`` (an empty
database of its own is created and dropped). Ends with ``name: value`` lines.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
LBD = Path(sys.executable).with_name("lbd")
AJOO = REPO / "bundles" / "lbd2021" / "chem" / "prize_winners" / "1_Ajoo" / "submission.csv"
BOUNDARY = "lbdbenchboundary7d1e"


# ------------------------------------------------------------------------- a tiny HTTP client


@dataclass
class Reply:
    status: int
    body: bytes


class Connection:
    """One keep-alive HTTP/1.1 connection (Content-Length responses only, as uvicorn sends)."""

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def request(self, raw: bytes) -> Reply:
        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        assert self.reader is not None
        self.writer.write(raw)
        head = await self.reader.readuntil(b"\r\n\r\n")
        lines = head.decode("latin-1").split("\r\n")
        status = int(lines[0].split(" ", 2)[1])
        length = 0
        close = False
        for line in lines[1:]:
            name, _, value = line.partition(":")
            if name.lower() == "content-length":
                length = int(value)
            elif name.lower() == "connection" and value.strip().lower() == "close":
                close = True
        body = await self.reader.readexactly(length) if length else b""
        if close:
            await self.close()
        return Reply(status, body)

    async def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            with suppress(OSError):
                await self.writer.wait_closed()
        self.reader = self.writer = None


def get_request(path: str, token: str | None = None, *, gzip: bool = True) -> bytes:
    """A GET as browsers and HTTP libraries send it (gzip accepted)."""
    auth = f"Authorization: Bearer {token}\r\n" if token else ""
    encoding = "Accept-Encoding: gzip\r\n" if gzip else ""
    return f"GET {path} HTTP/1.1\r\nHost: bench\r\n{auth}{encoding}\r\n".encode()


def upload_request(path: str, token: str, filename: str, data: bytes) -> bytes:
    body = (
        (
            f'--{BOUNDARY}\r\nContent-Disposition: form-data; name="file"; '
            f'filename="{filename}"\r\nContent-Type: text/csv\r\n\r\n'
        ).encode()
        + data
        + f"\r\n--{BOUNDARY}--\r\n".encode()
    )
    head = (
        f"POST {path} HTTP/1.1\r\nHost: bench\r\nAuthorization: Bearer {token}\r\n"
        f"Content-Type: multipart/form-data; boundary={BOUNDARY}\r\n"
        f"Content-Length: {len(body)}\r\n\r\n"
    ).encode()
    return head + body


# ------------------------------------------------------------------------- the server


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@dataclass
class Server:
    url: str
    host: str
    port: int
    organizer: str
    process: subprocess.Popen[str]
    database_url: str


@contextmanager
def serve(data_dir: Path, database_url: str, env_extra: dict[str, str]) -> Iterator[Server]:
    port = free_port()
    env = {
        **os.environ,
        "LBD_DATA_DIR": str(data_dir),
        "LBD_DATABASE_URL": database_url,
        "LBD_WORKERS": "0",  # the API alone: nothing evaluates during the bench
        "LBD_QUEUE": "embedded",
        **env_extra,
    }
    log = (data_dir / "serve.log").open("w")
    process = subprocess.Popen(
        [str(LBD), "serve", "--port", str(port), "--log-level", "warning"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=log,
        text=True,
    )
    try:
        assert process.stdout is not None
        line = process.stdout.readline()
        if "shown only this once" not in line:
            raise RuntimeError(f"lbd serve did not print a token: {line!r}")
        token = line.rsplit(" ", 1)[-1].strip()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=1):
                    break
            except OSError:
                time.sleep(0.2)
        time.sleep(0.5)
        yield Server(f"http://127.0.0.1:{port}", "127.0.0.1", port, token, process, database_url)
    finally:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(60)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(10)
        log.close()


def api_json(
    server: Server, method: str, path: str, body: Any = None, token: str | None = None
) -> Any:
    import httpx

    headers = {"Authorization": f"Bearer {token or server.organizer}"}
    response = httpx.request(method, server.url + path, json=body, headers=headers, timeout=120)
    if response.status_code >= 400:
        raise RuntimeError(f"{method} {path}: {response.status_code} {response.text}")
    return response.json()


# ------------------------------------------------------------------------- CPU of the server


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of one process (0 when it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _children(pid: int) -> list[int]:
    try:
        found = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except FileNotFoundError:
        return []
    return [int(child) for child in found]


def server_cpu(server: Server, api_processes: int) -> tuple[float, float]:
    """(API processes, every process of the server): CPU seconds so far. With one API process
    it is ``lbd serve`` itself; with several, uvicorn's children of it."""
    pid = server.process.pid
    children = _children(pid)
    everything = _cpu_seconds(pid) + sum(_cpu_seconds(c) for c in children)
    api = sum(_cpu_seconds(c) for c in children) if api_processes > 1 else _cpu_seconds(pid)
    return api, everything


# ------------------------------------------------------------------------- uploads


def variants(n: int) -> list[bytes]:
    """``n`` distinct valid CHEM files: Ajoo's with one U cell of one row nudged."""
    lines = AJOO.read_bytes().decode().splitlines()
    header = lines[0].split(",")
    u_columns = [i for i, name in enumerate(header) if name.startswith("U")]
    out = []
    for k in range(n):
        row = 1 + k % (len(lines) - 1)
        cells = lines[row].split(",")
        col = u_columns[k % len(u_columns)]
        cells[col] = repr(float(cells[col]) + (k + 1) * 1e-9)
        changed = [*lines[:row], ",".join(cells), *lines[row + 1 :]]
        out.append(("\n".join(changed) + "\n").encode())
    return out


async def run_uploads(
    server: Server, phase_id: int, tokens: list[str], files: list[bytes]
) -> tuple[int, list[int], float, list[str]]:
    path = f"/api/v1/phases/{phase_id}/submissions"
    requests = [
        upload_request(path, tokens[i % len(tokens)], "submission.csv", data)
        for i, data in enumerate(files)
    ]
    by_client: list[list[bytes]] = [requests[i :: len(tokens)] for i in range(len(tokens))]
    accepted: list[int] = []
    errors: list[str] = []

    async def client(mine: list[bytes]) -> None:
        conn = Connection(server.host, server.port)
        for raw in mine:
            reply = await conn.request(raw)
            if reply.status == 201:
                accepted.append(int(json.loads(reply.body)["id"]))
            else:
                errors.append(f"{reply.status} {reply.body[:200]!r}")
        await conn.close()

    t0 = time.perf_counter()
    await asyncio.gather(*(client(mine) for mine in by_client))
    wall = time.perf_counter() - t0
    return len(accepted), accepted, wall, errors


def check_no_loss(database_url: str, accepted: list[int], data_dir: Path) -> int:
    """Accepted uploads missing their row, their queued evaluation or their blob."""
    from sqlalchemy import create_engine, select

    from server.db.models import Evaluation, EvaluationState, StoredBlob, Submission

    engine = create_engine(database_url)
    with engine.connect() as conn:
        rows = {
            row[0]: row[1]
            for row in conn.execute(
                select(Submission.id, Submission.sha256).where(Submission.id.in_(accepted))
            )
        }
        queued = set(
            conn.execute(
                select(Evaluation.submission_id).where(
                    Evaluation.submission_id.in_(accepted),
                    Evaluation.state == EvaluationState.QUEUED,
                )
            ).scalars()
        )
        blobs = set(
            conn.execute(
                select(StoredBlob.sha256).where(StoredBlob.sha256.in_(set(rows.values())))
            ).scalars()
        )
    engine.dispose()
    lost = 0
    for sid in accepted:
        if sid not in rows or sid not in queued or rows[sid] not in blobs:
            lost += 1
    return lost


# ------------------------------------------------------------------------- leaderboard


def seed_board(database_url: str, phase_id: int, submissions: int, teams: int) -> None:
    """Scored submissions straight into the database (what 10,000 evaluations would leave)."""
    from sqlalchemy import create_engine, insert, select

    from server.db.models import (
        Evaluation,
        EvaluationState,
        ResultSet,
        Submission,
        SystemResult,
        Team,
        User,
    )
    from server.db.models.accounts import Role

    rng = random.Random(2021)
    engine = create_engine(database_url)
    start = datetime(2021, 10, 1, tzinfo=UTC)
    with engine.begin() as conn:
        rs_id = conn.execute(
            select(ResultSet.id).where(ResultSet.phase_id == phase_id, ResultSet.official)
        ).scalar_one()
        names = [f"board-team-{i:05d}" for i in range(teams)]
        conn.execute(insert(Team), [{"name": n, "created_at": start} for n in names])
        team_ids = {
            row[0]: row[1]
            for row in conn.execute(select(Team.name, Team.id).where(Team.name.in_(names)))
        }
        conn.execute(
            insert(User),
            [
                {"name": f"user-{n}", "role": Role.PARTICIPANT, "team_id": team_ids[n],
                 "active": True, "created_at": start}
                for n in names
            ],
        )  # fmt: skip
        user_ids = {
            row[0]: row[1]
            for row in conn.execute(
                select(User.team_id, User.id).where(User.team_id.in_(list(team_ids.values())))
            )
        }
        sha = "0" * 64
        batch = 2000
        made = 0
        while made < submissions:
            chunk = range(made, min(made + batch, submissions))
            subs = []
            for k in chunk:
                team = team_ids[names[k % teams]]
                subs.append(
                    {"phase_id": phase_id, "team_id": team, "user_id": user_ids[team],
                     "filename": "submission.csv", "sha256": sha, "size": 1,
                     "created_at": start + timedelta(seconds=k), "charged": True,
                     "selected": False, "upload_info": {}}
                )  # fmt: skip
            ids = conn.execute(insert(Submission).returning(Submission.id), subs).scalars().all()
            evals = [
                {"submission_id": sid, "phase_id": phase_id, "result_set_id": rs_id,
                 "evaluator_version": "bench", "track": "chem", "state": EvaluationState.DONE,
                 "priority": 0, "rerun": False, "attempts": 1, "dispatches": 0,
                 "queued_at": start, "finished_at": start, "progress_done": 600,
                 "progress_total": 600, "verdict": "scored", "score": rng.uniform(0.08, 3.0),
                 "location": {}, "summary": {}, "warnings": [], "provenance": {}}
                for sid in ids
            ]  # fmt: skip
            eids = conn.execute(insert(Evaluation).returning(Evaluation.id), evals).scalars().all()
            conn.execute(
                insert(SystemResult),
                [
                    {"evaluation_id": eid, "system": f"system_{s:02d}", "kind": None,
                     "score": rng.uniform(0.01, 5.0), "terms": {}}
                    for eid in eids
                    for s in range(1, 13)
                ],
            )  # fmt: skip
            made += len(ids)
    engine.dispose()


async def run_gets(server: Server, path: str, clients: int, total: int) -> list[float]:
    raw = get_request(path)
    latencies: list[float] = []
    remaining = [total]

    async def client() -> None:
        conn = Connection(server.host, server.port)
        while remaining[0] > 0:
            remaining[0] -= 1
            t0 = time.perf_counter()
            reply = await conn.request(raw)
            latencies.append(time.perf_counter() - t0)
            if reply.status != 200:
                raise RuntimeError(f"GET {path}: {reply.status} {reply.body[:200]!r}")
        await conn.close()

    await asyncio.gather(*(client() for _ in range(clients)))
    return latencies


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    k = max(0, min(len(ordered) - 1, round(q / 100 * (len(ordered) - 1))))
    return ordered[k]


# ------------------------------------------------------------------------- one configuration


@dataclass
class Figures:
    uploads_per_second: float
    accepted: int
    rejected: int
    lost: int
    p50_ms: float
    p99_ms: float
    board_rows: int
    board_bytes: int
    board_wire_bytes: int
    api_cpu_ms: float = 0.0
    server_cpu_ms: float = 0.0
    miss_ms: float = 0.0
    miss_min_ms: float = 0.0
    board_miss_ms: float = 0.0
    board_reference_ms: float = 0.0


def setup_users(server: Server, phase_id: int, clients: int) -> list[str]:
    api_json(server, "PATCH", f"/api/v1/phases/{phase_id}", {"unlimited_quota": True})
    suffix = uuid.uuid4().hex[:6]
    return [
        api_json(server, "POST", "/api/v1/users",
                 {"name": f"load-{suffix}-{i}", "team": f"load-{suffix}-{i}", "role": "participant"})["token"]
        for i in range(clients)
    ]  # fmt: skip


def measure(
    args: argparse.Namespace,
    database_url: str,
    env: dict[str, str],
    uploads: int,
    gets: int,
    *,
    misses: bool = True,
) -> Figures:
    data_dir = Path(tempfile.mkdtemp(prefix="lbd-api-load-"))
    try:
        with serve(data_dir, database_url, env) as server:
            phase = api_json(
                server, "GET", "/api/v1/competitions/lbd2021/tracks/chem/phases/validation"
            )
            board_phase = api_json(
                server, "GET", "/api/v1/competitions/lbd2021/tracks/chem/phases/final"
            )
            tokens = setup_users(server, phase["id"], args.clients)
            files = variants(args.warmup + uploads)
            asyncio.run(run_uploads(server, phase["id"], tokens, files[: args.warmup]))
            processes = int(env.get("LBD_API_PROCESSES", "1"))
            cpu_before = server_cpu(server, processes)
            n_ok, accepted, wall, errors = asyncio.run(
                run_uploads(server, phase["id"], tokens, files[args.warmup :])
            )
            cpu_after = server_cpu(server, processes)
            for e in errors[:5]:
                print(f"  rejected: {e}", file=sys.stderr)
            lost = check_no_loss(database_url, accepted, data_dir)

            # the board: the final phase (no uploads of its own), made public for the bench
            api_json(
                server, "PATCH", f"/api/v1/phases/{board_phase['id']}", {"visibility": "public"}
            )
            seed_board(database_url, board_phase["id"], args.board_submissions, args.board_teams)
            path = f"/api/v1/phases/{board_phase['id']}/leaderboard"
            asyncio.run(run_gets(server, path, args.clients, min(100, gets)))  # warm-up
            latencies = asyncio.run(run_gets(server, path, args.clients, gets))
            body = asyncio.run(_one(server, path, gzip=False))
            wire = asyncio.run(_one(server, path, gzip=True))
            rows = len(json.loads(body)["rows"])
            timed = (
                measure_misses(server, database_url, board_phase["id"], path, args)
                if misses
                else {}
            )
        return Figures(
            uploads_per_second=n_ok / wall,
            accepted=n_ok,
            rejected=len(errors),
            lost=lost,
            p50_ms=percentile(latencies, 50) * 1000,
            p99_ms=percentile(latencies, 99) * 1000,
            board_rows=rows,
            board_bytes=len(body),
            board_wire_bytes=len(wire),
            api_cpu_ms=1000 * (cpu_after[0] - cpu_before[0]) / max(n_ok, 1),
            server_cpu_ms=1000 * (cpu_after[1] - cpu_before[1]) / max(n_ok, 1),
            **timed,
        )
    finally:
        shutil.rmtree(data_dir, ignore_errors=True)


def measure_misses(
    server: Server, database_url: str, phase_id: int, path: str, args: argparse.Namespace
) -> dict[str, float]:
    """The first GET after each of ``--board-misses`` new results (through the server), and the
    service's board after a new result against the reference computation (in this process)."""
    if args.board_misses <= 0:
        return {}
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import statistics

    from leaderboard_render import Results, timings_after

    from server.boards import computation
    from server.db.engine import Database
    from server.db.models import Phase
    from server.services.visibility import official_result_set

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.support: the checkout
    from tests.support import board_reference

    db = Database(database_url)
    try:
        results = Results(db, phase_id, [f"system_{s:02d}" for s in range(1, 13)])
        latencies = []
        for _ in range(args.board_misses):
            results.record()
            t0 = time.perf_counter()
            asyncio.run(_one(server, path, gzip=True))
            latencies.append((time.perf_counter() - t0) * 1000)

        def compute(how: Any) -> Any:
            with db.read() as session:
                phase = session.get(Phase, phase_id)
                return how(session, phase, official_result_set(session, phase_id))

        repeat = max(3, args.board_misses // 3)
        fast = timings_after(results.record, lambda: compute(computation.board), repeat)
        reference = timings_after(
            results.record, lambda: compute(board_reference.reference_board), repeat
        )
    finally:
        db.dispose()
    return {
        "miss_ms": statistics.median(latencies),
        "miss_min_ms": min(latencies),
        "board_miss_ms": fast[1],
        "board_reference_ms": reference[1],
    }


async def _one(server: Server, path: str, *, gzip: bool) -> bytes:
    conn = Connection(server.host, server.port)
    reply = await conn.request(get_request(path, gzip=gzip))
    await conn.close()
    return reply.body


@contextmanager
def fresh_database(url: str | None) -> Iterator[str]:
    """An empty database: a SQLite file in a temp dir, or a new PostgreSQL database on ``url``."""
    if url is None:
        root = Path(tempfile.mkdtemp(prefix="lbd-api-load-db-"))
        try:
            yield f"sqlite:///{root / 'lbd.sqlite3'}"
        finally:
            shutil.rmtree(root, ignore_errors=True)
        return
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.support: the checkout
    from tests.support.scratch_database import scratch_database as postgres_scratch

    with postgres_scratch(url, "lbd_bench") as scratch:
        yield scratch


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--database-url", default=None, help="PostgreSQL server URL (default SQLite)"
    )
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--uploads", type=int, default=3000)
    parser.add_argument("--warmup", type=int, default=100)
    parser.add_argument("--board-submissions", type=int, default=10_000)
    parser.add_argument("--board-teams", type=int, default=1000)
    parser.add_argument("--board-requests", type=int, default=5000)
    parser.add_argument("--board-misses", type=int, default=15, help="0: skip")
    parser.add_argument("--api-processes", type=int, default=None, help="LBD_API_PROCESSES")
    parser.add_argument("--skip-baseline", action="store_true")
    args = parser.parse_args()

    env: dict[str, str] = {}
    if args.api_processes is not None:
        env["LBD_API_PROCESSES"] = str(args.api_processes)
    load_before = os.getloadavg()[0]
    with fresh_database(args.database_url) as url:
        fast = measure(args, url, env, args.uploads, args.board_requests)
    base = None
    if not args.skip_baseline:
        with fresh_database(args.database_url) as url:
            base = measure(
                args,
                url,
                {"LBD_API_PROCESSES": "1", "LBD_LEADERBOARD_CACHE": "false"},
                max(args.uploads // 3, 200),
                max(args.board_requests // 10, 200),
                misses=False,
            )
    backend = "postgresql" if args.database_url else "sqlite"
    print(f"database: {backend}")
    print(f"clients: {args.clients}")
    print(f"board_rows: {fast.board_rows}")
    print(f"board_bytes: {fast.board_bytes}")
    print(f"board_gzip_bytes: {fast.board_wire_bytes}")
    print(f"load_average_1min_before: {load_before:.2f}")
    print(f"load_average_1min_after: {os.getloadavg()[0]:.2f}")
    print(f"accepted: {fast.accepted}")
    print(f"rejected: {fast.rejected}")
    print(f"lost: {fast.lost}")
    if base is not None:
        print(f"baseline_uploads_per_second: {base.uploads_per_second:.1f}")
        print(f"baseline_leaderboard_p50_ms: {base.p50_ms:.2f}")
        print(f"baseline_leaderboard_p99_ms: {base.p99_ms:.2f}")
        print(f"baseline_lost: {base.lost}")
        print(f"baseline_api_cpu_ms_per_upload: {base.api_cpu_ms:.2f}")
        print(f"uploads_ratio: {fast.uploads_per_second / base.uploads_per_second:.2f}")
        print(f"leaderboard_p99_ratio: {base.p99_ms / fast.p99_ms:.1f}")
    if args.board_misses > 0:
        print(f"leaderboard_miss_min_ms: {fast.miss_min_ms:.2f}")
        print(f"board_miss_ms: {fast.board_miss_ms:.2f}")
        print(f"board_reference_ms: {fast.board_reference_ms:.2f}")
        print(f"board_miss_speedup: {fast.board_reference_ms / fast.board_miss_ms:.1f}")
        print(f"leaderboard_miss_ms: {fast.miss_ms:.2f}")
    print(f"server_cpu_ms_per_upload: {fast.server_cpu_ms:.2f}")
    print(f"api_cpu_ms_per_upload: {fast.api_cpu_ms:.2f}")
    print(f"uploads_per_second: {fast.uploads_per_second:.1f}")
    print(f"leaderboard_p50_ms: {fast.p50_ms:.2f}")
    print(f"leaderboard_p99_ms: {fast.p99_ms:.2f}")
    ok = fast.lost == 0 and fast.rejected == 0 and (base is None or base.lost == 0)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
