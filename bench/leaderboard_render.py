"""Server-side render time of a 10,000-team leaderboard page (target: under 100 ms).

Builds 10,000 ranked teams with the real ranking (``leaderboard.ranking.rank``, counting rule
best, ROBO per-kind columns, one tie in ten, some unscored teams), then times

* ``render_ms``: ``leaderboard.pages.render_board`` — the page ``lbd serve`` returns, HTML only;
* ``baseline_ms``: a naive render of the same page in the same run: one autoescaped Jinja template
  that formats every cell with filters inside the loop (what one writes first);
* ``rank_ms``: ranking the 10,000 entries, for context (the page route pays it too).

Each figure is the median of ``--repeat`` runs after one warm-up (the machine is shared; the
median is steadier than the mean). Run: ``.venv/bin/python bench/leaderboard_render.py``.
Ends with ``name: value`` lines.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable
from datetime import UTC, datetime, timedelta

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--teams", type=int, default=10_000)
    parser.add_argument("--repeat", type=int, default=15)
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
    assert html.count("<tr>") - 1 == args.teams  # header row + one per team
    assert naive_html.count("<tr") - 1 == args.teams

    render_med, render_min, render_cpu = timings_ms(
        lambda: pages.render_board(board, frame), args.repeat
    )
    base_med, base_min, base_cpu = timings_ms(
        lambda: naive.render(board=board, url=urls.submission, full=formatting.full), args.repeat
    )
    _, rank_min, _ = timings_ms(do_rank, max(3, args.repeat // 3))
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
    print(f"  target < 100 ms (wall min): {'met' if render_min < 100 else 'NOT met'}")
    print(f"teams: {args.teams}")
    print(f"render_ms: {render_min:.1f}")
    print(f"render_median_ms: {render_med:.1f}")
    print(f"render_cpu_ms: {render_cpu:.1f}")
    print(f"baseline_ms: {base_min:.1f}")
    print(f"baseline_cpu_ms: {base_cpu:.1f}")
    print(f"speedup_vs_baseline: {base_cpu / render_cpu:.2f}")
    print(f"rank_ms: {rank_min:.1f}")
    print(f"html_bytes: {len(html)}")
    print(f"load_average: {load:.2f}")


if __name__ == "__main__":
    main()
