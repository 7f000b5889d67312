"""Server-side render time of a 10,000-team leaderboard page (target: under 100 ms), and what
the first request after a change costs.

Builds 10,000 ranked teams with the real ranking (``leaderboard.ranking.rank``, counting rule
best, ROBO per-kind columns, one tie in ten, some unscored teams), then times

* ``render_ms``: ``leaderboard.pages.render_board`` — the page ``lbd serve`` returns, HTML only;
* ``baseline_ms``: a naive render of the same page in the same run: one autoescaped Jinja template
  that formats every cell with filters inside the loop (what one writes first);
* ``rank_ms``: ranking the 10,000 entries, for context;
* ``route_ms`` / ``route_miss_ms``: the whole page as ``lbd serve`` answers
  ``GET /tracks/chem/phases/validation`` (FastAPI app in-process, SQLite or ``--database-url``)
  with 10,000 teams written into the database (two scored submissions each, the phase's 6
  systems): served from the board cached for the phase's current generation, and the first
  request after a change (one new scored result recorded, as a worker records it, generation
  bumped: database read, ranking, render). ``route_uncached_ms`` is the same route with the
  cache disabled (``LBD_LEADERBOARD_CACHE=false``), the baseline for ``route_speedup``;
  ``route_miss_reference_ms`` the miss with the board computed the straightforward way
  (``tests.support.board_reference``, the service's code before it was made fast), in the
  same run on the same database;
* ``api_miss_ms`` / ``api_miss_reference_ms``: the same for the leaderboard JSON
  (``GET /api/v1/phases/{id}/leaderboard``);
* ``board_miss_ms`` / ``board_reference_ms``: ``server.boards.computation.board`` alone after
  a new result, against ``board_reference.reference_board`` (both checked equal first);
  ``board_cold_ms``: the fast board with nothing kept from an earlier board (a process's first
  board of a result set). ``--no-route`` skips the database part.

With ``--database-url postgresql+psycopg://...`` the database part runs on a scratch database
created on that server (and dropped). Wall times are the minimum of ``--repeat`` runs after one
warm-up (the machine is shared: the minimum has the least interference; medians and CPU time are
printed too). Run: ``.venv/bin/python bench/leaderboard_render.py``. Ends with ``name: value``
lines.
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from jinja2 import Environment

from leaderboard import formatting, pages, urls
from leaderboard.board import Board, PhaseTab, board_rows, robo_kind_columns
from leaderboard.entries import Entry
from leaderboard.frame import Frame
from leaderboard.ranking import rank

KINDS = (("Prismatic2", "bumblebee"), ("Rotational2", "beetle"), ("Rotational3", "butterfly"))

NAIVE = """<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>{{ board.title }}</title></head>
<body><main><h1>{{ board.title }}</h1><table><thead><tr><th scope="col">Rank</th><th scope="col">Team</th>
<th scope="col">Score</th>{% for c in board.columns %}<th scope="col">{{ c.label }}</th>{% endfor %}
<th scope="col">Submissions</th><th scope="col">Counted at</th></tr></thead><tbody>
{% for r in board.rows %}<tr data-team="{{ r.team|lower }}"><td>{{ r.rank if r.rank is not none else "" }}</td>
<th scope="row">{% if r.submission_id is not none %}<a href="{{ url(r.submission_id) }}">{{ r.team }}</a>{% else %}{{ r.team }}{% endif %}</th>
<td data-v="{{ full(r.score) }}">{{ r.score|num(board.precision) }}</td>
{% for v in r.columns %}<td data-v="{{ full(v) }}">{{ v|num(board.precision) }}</td>{% endfor %}
<td>{{ r.submissions }}</td><td><time datetime="{{ r.submitted_at|iso }}">{{ r.submitted_at|ts }}</time></td></tr>
{% endfor %}</tbody></table></main></body></html>"""


def build_board(teams: int) -> tuple[Board, Callable[[], object]]:
    start = datetime(2021, 10, 1, tzinfo=UTC)
    entries = []
    for i in range(teams):
        score = None if i % 97 == 0 else 1.0 + (i // 10) * 0.0137  # ten teams share each score
        for j in range(2):  # two submissions per team; best counts
            entries.append(
                Entry(
                    team=f"team-{i:05d} {'<&>' if i % 500 == 0 else ''}",
                    submission_id=2 * i + j,
                    submitted_at=start + timedelta(minutes=2 * i + j),
                    score=None if score is None else score + j * 0.5,
                    columns={
                        kind: (None if score is None else score * (k + 1))
                        for k, (kind, _) in enumerate(KINDS)
                    },
                    order=2 * i + j,
                )
            )

    def do_rank() -> object:
        return rank(entries, "best")

    columns = robo_kind_columns(KINDS)
    ranked = rank(entries, "best")
    board = Board(
        competition="Learning by Doing 2021",
        track="robo",
        phase="validation",
        title="ROBO · validation",
        columns=columns,
        rows=board_rows(ranked, columns),
        precision=formatting.precision_for("robo"),
        updated_at=start,
    )
    return board, do_rank


def timings_ms(fn: Callable[[], object], repeat: int) -> tuple[float, float, float]:
    """(median wall, minimum wall, minimum CPU) of ``repeat`` calls after a warm-up, in ms.

    The machine is shared: the minimum is the cost with the least interference from other
    processes, the median shows the noise, and the process CPU time is the intrinsic cost.
    """
    fn()  # warm-up: template compilation, caches
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - t0) * 1000)
        cpu.append((time.process_time() - c0) * 1000)
    return statistics.median(wall), min(wall), min(cpu)


def timings_after(
    prepare: Callable[[], object], fn: Callable[[], object], repeat: int
) -> tuple[float, float, float]:
    """As :func:`timings_ms`, timing ``fn`` only, each call right after an untimed ``prepare``."""
    prepare()
    fn()
    wall, cpu = [], []
    for _ in range(repeat):
        prepare()
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - t0) * 1000)
        cpu.append((time.process_time() - c0) * 1000)
    return statistics.median(wall), min(wall), min(cpu)


# ------------------------------------------------------------------------- the route, end to end


def seed_phase(database_url: str, phase_id: int, systems: list[str], teams: int) -> None:
    """``teams`` teams with two scored submissions each, straight into the database (what their
    evaluations would leave), per-system results included."""
    import random

    from sqlalchemy import create_engine, insert, select

    from server.db.models import (
        Evaluation,
        EvaluationState,
        ResultSet,
        Role,
        Submission,
        SystemResult,
        Team,
        User,
    )

    rng = random.Random(2021)
    start = datetime(2021, 10, 1, tzinfo=UTC)
    engine = create_engine(database_url)
    with engine.begin() as conn:
        rs_id = conn.execute(
            select(ResultSet.id).where(ResultSet.phase_id == phase_id, ResultSet.official)
        ).scalar_one()
        names = [f"team-{i:05d}{' <&>' if i % 500 == 0 else ''}" for i in range(teams)]
        conn.execute(insert(Team), [{"name": n, "created_at": start} for n in names])
        team_ids = dict(conn.execute(select(Team.name, Team.id).where(Team.name.in_(names))).all())
        conn.execute(
            insert(User),
            [
                {"name": f"user-{i}", "role": Role.PARTICIPANT, "team_id": team_ids[n],
                 "active": True, "created_at": start}
                for i, n in enumerate(names)
            ],
        )  # fmt: skip
        users = dict(
            conn.execute(select(User.team_id, User.id).where(User.team_id.isnot(None))).all()
        )
        for first in range(0, teams, 1000):
            subs = [
                {"phase_id": phase_id, "team_id": team_ids[n], "user_id": users[team_ids[n]],
                 "filename": "submission.csv", "sha256": "0" * 64, "size": 1,
                 "created_at": start + timedelta(seconds=2 * i + j), "charged": True,
                 "selected": False, "upload_info": {}}
                for i, n in enumerate(names[first : first + 1000], start=first)
                for j in range(2)
            ]  # fmt: skip
            ids = conn.execute(insert(Submission).returning(Submission.id), subs).scalars().all()
            evals = [
                {"submission_id": sid, "phase_id": phase_id, "result_set_id": rs_id,
                 "evaluator_version": "bench", "track": "chem", "state": EvaluationState.DONE,
                 "priority": 0, "rerun": False, "attempts": 1, "dispatches": 0,
                 "queued_at": start, "finished_at": start, "progress_done": 300,
                 "progress_total": 300, "verdict": "scored",
                 "score": round(rng.uniform(0.08, 3.0), 3),  # rounded: ties on the board
                 "location": {}, "summary": {}, "warnings": [], "provenance": {}}
                for sid in ids
            ]  # fmt: skip
            eids = conn.execute(insert(Evaluation).returning(Evaluation.id), evals).scalars().all()
            conn.execute(
                insert(SystemResult),
                [
                    {"evaluation_id": eid, "system": name, "kind": None,
                     "score": rng.uniform(0.01, 5.0), "terms": {}}
                    for eid in eids
                    for name in systems
                ],
            )  # fmt: skip
    engine.dispose()


class Results:
    """New scored results for the seeded teams, recorded as a worker records one: the
    evaluation done with its score and per-system results, the phase's generation bumped, in
    one transaction."""

    def __init__(self, db: Any, phase_id: int, systems: list[str]) -> None:
        from sqlalchemy import func, select

        from server.db.models import ResultSet, Submission, User

        self.db, self.phase_id, self.systems = db, phase_id, systems
        self.rng = random.Random(7)
        with db.read() as session:
            self.result_set = session.execute(
                select(ResultSet.id).where(ResultSet.phase_id == phase_id, ResultSet.official)
            ).scalar_one()
            on_board = select(Submission.team_id).where(Submission.phase_id == phase_id)
            self.members = session.execute(
                select(User.team_id, User.id).where(User.team_id.in_(on_board.distinct()))
            ).all()
            latest = session.execute(select(func.max(Submission.created_at))).scalar_one()
        self.now = latest

    def record(self) -> None:
        from sqlalchemy import insert

        from server.boards import generation
        from server.db.models import Evaluation, EvaluationState, Submission, SystemResult

        team_id, user_id = self.rng.choice(self.members)
        self.now += timedelta(seconds=1)
        with self.db.write() as session:
            conn = session.connection()
            sid = conn.execute(
                insert(Submission).returning(Submission.id),
                {"phase_id": self.phase_id, "team_id": team_id, "user_id": user_id,
                 "filename": "submission.csv", "sha256": "0" * 64, "size": 1,
                 "created_at": self.now, "upload_info": {}},
            ).scalar_one()  # fmt: skip
            eid = conn.execute(
                insert(Evaluation).returning(Evaluation.id),
                {"submission_id": sid, "phase_id": self.phase_id,
                 "result_set_id": self.result_set, "evaluator_version": "bench",
                 "track": "chem", "state": EvaluationState.DONE, "attempts": 1,
                 "queued_at": self.now, "finished_at": self.now, "verdict": "scored",
                 "score": round(self.rng.uniform(0.08, 3.0), 3), "summary": {}},
            ).scalar_one()  # fmt: skip
            conn.execute(
                insert(SystemResult),
                [{"evaluation_id": eid, "system": name, "kind": None,
                  "score": self.rng.uniform(0.01, 5.0), "terms": {}} for name in self.systems],
            )  # fmt: skip
            generation.bump(session, self.phase_id)


def _time_route(
    client: Any, results: Results, phase_id: int, teams: int, repeat: int, *, cached: bool
) -> dict[str, float]:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.support: the checkout
    from server.boards import computation
    from tests.support import board_reference

    def get() -> None:
        response = client.get("/c/lbd2021/tracks/chem/phases/validation")
        assert response.status_code == 200
        assert response.content.count(b"<tr>") - 1 == teams  # (no decoding: not the server's)

    def get_json() -> None:
        response = client.get(f"/api/v1/phases/{phase_id}/leaderboard")  # gzip, as browsers
        assert response.status_code == 200
        assert response.content.count(b'"rank":') == teams  # (no JSON parse: not the server's)

    if not cached:
        return {"route_uncached_ms": timings_ms(get, max(3, repeat // 3))[1]}
    median, minimum, _ = timings_ms(get, repeat)
    misses = max(3, repeat // 3)
    out = {
        "route_ms": minimum,
        "route_median_ms": median,
        "route_miss_ms": timings_after(results.record, get, misses)[1],
        "api_miss_ms": timings_after(results.record, get_json, misses)[1],
    }
    fast = computation.board
    computation.board = board_reference.reference_board  # the old computation, same app
    try:
        out["route_miss_reference_ms"] = timings_after(results.record, get, 3)[1]
        out["api_miss_reference_ms"] = timings_after(results.record, get_json, 3)[1]
    finally:
        computation.board = fast
    return out


def service_timings(db: Any, results: Results, repeat: int) -> dict[str, float]:
    """``computation.board`` after a new result, without it kept figures, and the reference."""
    from server.db.models import Phase

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.support: the checkout
    from server.boards import computation, figures
    from server.services.visibility import official_result_set
    from tests.support import board_reference

    def compute(how: Callable[..., Any]) -> Any:
        with db.read() as session:
            phase = session.get(Phase, results.phase_id)
            return how(session, phase, official_result_set(session, results.phase_id))

    results.record()
    assert compute(computation.board) == compute(board_reference.reference_board)
    with db.engine.connect() as conn:
        kept = figures.store_for(conn)
    miss_median, miss_min, miss_cpu = timings_after(
        results.record, lambda: compute(computation.board), repeat
    )
    return {
        "board_miss_ms": miss_min,
        "board_miss_median_ms": miss_median,
        "board_miss_cpu_ms": miss_cpu,
        "board_cold_ms": timings_after(kept.forget, lambda: compute(computation.board), 3)[1],
        "board_reference_ms": timings_after(
            results.record, lambda: compute(board_reference.reference_board), 3
        )[1],
    }


@contextmanager
def scratch_database(server_url: str | None, root: Path) -> Iterator[str]:
    """A SQLite file under ``root``, or a new database on the PostgreSQL server ``server_url``
    (dropped afterwards)."""
    if server_url is None:
        yield f"sqlite:///{root / 'lbd.sqlite3'}"
        return
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.support: the checkout
    from tests.support.scratch_database import scratch_database as postgres_scratch

    with postgres_scratch(server_url, "lbd_bench") as scratch:
        yield scratch


def route_timings(teams: int, repeat: int, server_url: str | None = None) -> dict[str, float]:
    """The page route, the API route and the service with ``teams`` teams in the database."""
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.bootstrap import load_competition, open_database
    from server.context import ServiceContext
    from server.settings import Settings
    from server.web import queries
    from simulators.bundle import default_bundle_path, load_bundle

    systems = [s.name for s in load_bundle(default_bundle_path()).chem.systems_for("validation")]
    with (
        tempfile.TemporaryDirectory(prefix="lbd-board-bench-") as tmp,
        scratch_database(server_url, Path(tmp)) as url,
    ):
        root = Path(tmp)
        out: dict[str, float] = {}
        for cached in (True, False):
            settings = Settings(
                data_dir=root / "data", database_url=url, workers=0, leaderboard_cache=cached
            )
            settings.data_dir.mkdir(exist_ok=True)
            db = open_database(settings)
            if cached:
                load_competition(db, settings)
                with db.read() as session:
                    comp = queries.competition(session)
                    assert comp is not None
                    phase_id = next(
                        p.id
                        for p in queries.phases(session, comp.id)
                        if (p.track.name, p.name) == ("chem", "validation")
                    )
                seed_phase(settings.resolved_database_url(), phase_id, systems, teams)
                db.checkpoint()  # as lbd serve's checkpointer does: reads not through a big WAL
            results = Results(db, phase_id, systems)
            ctx = ServiceContext.build(settings, db=db)
            with TestClient(create_app(settings, context=ctx)) as client:
                out |= _time_route(client, results, phase_id, teams, repeat, cached=cached)
            if cached:
                out |= service_timings(db, results, repeat)
            db.dispose()
        return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--teams", type=int, default=10_000)
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--no-route", action="store_true", help="skip the database part")
    parser.add_argument(
        "--database-url", default=None, help="a PostgreSQL server URL (default: SQLite)"
    )
    args = parser.parse_args()

    board, do_rank = build_board(args.teams)
    assert len(board.rows) == args.teams
    frame = Frame(
        competition=board.competition,
        boards=(PhaseTab("robo", "validation", "ROBO · validation"),),
    )
    env = Environment(autoescape=True)
    env.filters.update(num=formatting.number, iso=formatting.iso, ts=formatting.timestamp)
    naive = env.from_string(NAIVE)

    html = pages.render_board(board, frame)
    naive_html = naive.render(board=board, url=urls.submission, full=formatting.full)
    assert html.count("<tr") - 1 == args.teams  # header row + one per team (unranked ones too)
    assert naive_html.count("<tr") - 1 == args.teams

    render_med, render_min, render_cpu = timings_ms(
        lambda: pages.render_board(board, frame), args.repeat
    )
    base_med, base_min, base_cpu = timings_ms(
        lambda: naive.render(board=board, url=urls.submission, full=formatting.full), args.repeat
    )
    _, rank_min, _ = timings_ms(do_rank, max(3, args.repeat // 3))
    route = {} if args.no_route else route_timings(args.teams, args.repeat, args.database_url)
    load = os.getloadavg()[0]

    print(f"leaderboard page, {args.teams} teams, ROBO per-kind columns, {args.repeat} runs")
    print(f"load average {load:.2f} on {os.cpu_count()} cores")
    print("                   wall median  wall min   CPU min   HTML")
    print(
        f"  render_board      {render_med:7.1f} ms {render_min:7.1f} ms {render_cpu:7.1f} ms"
        f"   {len(html) / 1e6:.2f} MB"
    )
    print(
        f"  naive baseline    {base_med:7.1f} ms {base_min:7.1f} ms {base_cpu:7.1f} ms"
        f"   {len(naive_html) / 1e6:.2f} MB"
    )
    print(f"  ranking (context)              {rank_min:7.1f} ms")
    if route:
        print(
            f"  GET {args.teams} teams, cached   {route['route_median_ms']:7.1f} ms "
            f"{route['route_ms']:7.1f} ms   (wall median / min)"
        )
        print(f"  GET after a new result (miss)  {route['route_miss_ms']:7.1f} ms")
        print(f"    the same, old board code     {route['route_miss_reference_ms']:7.1f} ms")
        print(f"  GET, cache disabled (baseline) {route['route_uncached_ms']:7.1f} ms")
        print(f"  API JSON after a new result    {route['api_miss_ms']:7.1f} ms")
        print(f"    the same, old board code     {route['api_miss_reference_ms']:7.1f} ms")
        print(
            f"  service board after a result   {route['board_miss_ms']:7.1f} ms "
            f"(median {route['board_miss_median_ms']:.1f}, CPU {route['board_miss_cpu_ms']:.1f})"
        )
        print(f"    nothing kept (cold)          {route['board_cold_ms']:7.1f} ms")
        print(f"    old board code (reference)   {route['board_reference_ms']:7.1f} ms")
    served = route.get("route_ms", render_min)
    print(f"  target < 100 ms (wall min): {'met' if served < 100 else 'NOT met'}")
    print(f"teams: {args.teams}")
    print(f"render_ms: {render_min:.1f}")
    print(f"render_median_ms: {render_med:.1f}")
    print(f"render_cpu_ms: {render_cpu:.1f}")
    print(f"baseline_ms: {base_min:.1f}")
    print(f"baseline_cpu_ms: {base_cpu:.1f}")
    print(f"speedup_vs_baseline: {base_cpu / render_cpu:.2f}")
    print(f"rank_ms: {rank_min:.1f}")
    print(f"html_bytes: {len(html)}")
    for name, value in route.items():
        print(f"{name}: {value:.1f}")
    if route:
        print(f"database: {'postgresql' if args.database_url else 'sqlite'}")
        print(f"route_speedup: {route['route_uncached_ms'] / route['route_ms']:.2f}")
        print(
            f"route_miss_speedup: {route['route_miss_reference_ms'] / route['route_miss_ms']:.2f}"
        )
        print(f"api_miss_speedup: {route['api_miss_reference_ms'] / route['api_miss_ms']:.2f}")
        print(f"board_miss_speedup: {route['board_reference_ms'] / route['board_miss_ms']:.2f}")
    print(f"load_average: {load:.2f}")


if __name__ == "__main__":
    main()
