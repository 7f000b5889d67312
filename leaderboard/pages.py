"""Renders the pages: one Jinja2 environment (autoescape on, strict undefined), one function per page.

Every function takes view data (dataclasses of this package) and returns HTML text; none of them
reads a database or a request. Values are formatted here, in plain Python, so the templates stay
simple loops — that is what keeps a 10,000-team board well under 100 ms.
"""

from __future__ import annotations

from collections.abc import Mapping
from datetime import datetime
from functools import cache
from pathlib import Path
from typing import Any

from jinja2 import Environment, FileSystemLoader, StrictUndefined
from markupsafe import Markup, escape

from leaderboard import formatting, urls
from leaderboard.board import Board, BoardRow
from leaderboard.frame import Frame
from leaderboard.organizer_page import ResultSetsPage, StatusPage
from leaderboard.overview_page import CompetitionList, OverviewPage
from leaderboard.participant_page import MePage
from leaderboard.static_files import version
from leaderboard.submission_page import SubmissionPage

__all__ = [
    "RULE_TEXT",
    "my_row",
    "render_board",
    "render_board_region",
    "render_competitions",
    "render_home",
    "render_me",
    "render_message",
    "render_overview",
    "render_publish_confirmation",
    "render_result_sets",
    "render_sign_in",
    "render_status",
    "render_submission",
    "static_url",
]

TEMPLATES_DIR = Path(__file__).resolve().parent / "templates"
RULE_TEXT: Mapping[str, str] = {
    "best": "the best scored submission",
    "last": "the last scored submission",
    "selected": "the submission the team selected",
}


def when(moment: datetime | None) -> Markup:
    """``<time datetime=…>`` of a moment, or an em dash when it is unknown."""
    if moment is None:
        return Markup(formatting.MISSING)
    return Markup('<time datetime="{}">{}</time>').format(
        formatting.iso(moment), formatting.timestamp(moment)
    )


def static_url(name: str) -> str:
    return urls.static(name, version(name))


@cache
def environment() -> Environment:
    """The shared, autoescaping template environment (templates in ``leaderboard/templates``)."""
    env = Environment(
        # a path next to this file, not PackageLoader: under pytest ``tests/leaderboard`` can make
        # ``leaderboard`` resolve as a namespace package without this directory
        loader=FileSystemLoader(TEMPLATES_DIR),
        autoescape=True,
        undefined=StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        auto_reload=False,
    )
    env.globals.update(
        urls=urls,
        static_url=static_url,
        iso=formatting.iso,
        timestamp=formatting.timestamp,
        number=formatting.number,
        duration=formatting.duration,
        when=when,
        relative=formatting.relative,
    )
    return env


def render(template: str, frame: Frame, **context: Any) -> str:
    """Render ``template`` with the page ``frame`` and ``context``."""
    return environment().get_template(template).render(frame=frame, **context)


#: One board row: whether its team is unranked (no scored submission), and the row's HTML. Only
#: the team name and the submission link come from users; both are escaped here.
BoardLine = tuple[bool, str]

#: Team names longer than this may be cut off on screen: their cell carries the full name in a
#: ``title`` (the link text itself is always the whole name, for screen readers and search).
LONG_TEAM = 20
#: The opening tag of a row whose team has no scored submission: listed last, without a rank.
UNRANKED_ROW = '<tr class="unranked">'
MY_ROW_ID = "my-team"


def board_lines(board: Board) -> list[BoardLine]:
    """The board's rows as HTML, in rank order.

    The page's script sorts numeric columns by their printed text (missing values last) and the
    score column by rank, which the ranking computed at full precision. This loop runs 10,000
    times per page (bench/leaderboard_render.py), hence the local names and one f-string per row:
    a row built in the template cost a third more.
    """
    spec = f".{board.precision}f"
    missing = formatting.MISSING

    def number(value: float | None) -> str:
        if value is None or value != value:  # not formatting.is_score(value), inlined: hot loop
            return missing
        text = format(value, spec)
        return text if text[-1] != "f" else ("∞" if value > 0 else "−∞")  # "inf"

    minute = formatting.minute_utc
    submission = urls.submission
    lines: list[BoardLine] = []
    append = lines.append
    for r in board.rows:
        when = minute(r.submitted_at)
        sid = r.submission_id
        team = escape(r.team)
        score = r.score
        ranked = score is not None and score == score  # formatting.is_score(score), inlined
        title = f' title="{team}"' if len(r.team) > LONG_TEAM else ""
        if sid is None:
            name = f"<span{title}>{team}</span>"
        else:
            href = f"/submissions/{sid}" if type(sid) is int else escape(submission(sid))
            name = f'<a href="{href}"{title}>{team}</a>'
        cells = "".join([f'<td class="num">{number(v)}</td>' for v in r.columns])
        counted = f'<time datetime="{when[:10]}T{when[11:]}Z">{when}</time>' if when else missing
        append(
            (
                not ranked,
                f"{'<tr>' if ranked else UNRANKED_ROW}"
                f"<td>{r.rank if ranked and r.rank is not None else missing}</td>"
                f'<th scope="row">{name}</th><td class="num">{number(score)}</td>{cells}'
                f'<td class="num">{r.submissions}</td><td>{counted}</td></tr>',
            )
        )
    return lines


def ranked_count(board: Board) -> int:
    """Rows with a score (the others are listed after them, unranked)."""
    return sum(1 for r in board.rows if formatting.is_score(r.score))


def render_board_region(board: Board) -> Markup:
    """The board's ``#board-region``: the row count and the table (or why there is none).

    It depends on the board alone, never on the viewer, so the server renders it once per board
    generation and reuses it (:class:`server.boards.cache.BoardPages`); it is the 10,000-row part. The
    signed-in team's row is marked per request (:func:`mark_row`).
    """
    labels = [c.label for c in board.columns]
    rows = [] if board.hidden else board_lines(board)
    html = (
        environment()
        .get_template("board_region.html.j2")
        .render(
            board=board,
            rows=rows,
            unranked=sum(1 for unranked, _ in rows if unranked),
            columns_caption="per-column means (" + ", ".join(labels) + ")",
        )
    )
    return Markup(html)  # rendered by the autoescaping environment above


def mark_row(region: Markup, row: BoardRow | None) -> Markup:
    """``region`` with the row of ``row`` (found by its submission link) marked as the viewer's:
    highlighted, ``aria-current``, and the target of the page's "your row" link."""
    if row is None or row.submission_id is None:
        return region
    link = f'<a href="{escape(urls.submission(row.submission_id))}"'
    at = region.find(link)
    start = region.rfind("<tr", 0, at) if at >= 0 else -1
    if start < 0:
        return region
    end = region.index(">", start)
    opening = region[start:end]
    classes = "unranked mine" if 'class="unranked"' in opening else "mine"
    marked = f'<tr class="{classes}" id="{MY_ROW_ID}" aria-current="true"'
    text = str(region)  # plain text: Markup + str would escape the new tag
    return Markup(text[:start] + marked + text[end:])


def my_row(board: Board, team: str | None) -> BoardRow | None:
    """The board row of ``team`` (the signed-in viewer's), if it is on the board."""
    if team is None or board.hidden:
        return None
    return next((r for r in board.rows if r.team == team), None)


def render_board(
    board: Board, frame: Frame, *, region: Markup | None = None, mine: BoardRow | None = None
) -> str:
    """The leaderboard page of one track and phase; ``region`` is a cached
    :func:`render_board_region` of this very board (rendered here when not given); ``mine`` the
    signed-in team's row, highlighted."""
    shown = render_board_region(board) if region is None else region
    return render(
        "leaderboard.html.j2",
        frame,
        board=board,
        region=mark_row(shown, mine),
        mine=mine,
        my_row_id=MY_ROW_ID,
        ranked=ranked_count(board) if mine is not None else 0,
        rule_text=RULE_TEXT.get(board.counting_rule, board.counting_rule),
        current_board=(board.slug, board.track, board.phase),
    )


def render_submission(page: SubmissionPage, frame: Frame) -> str:
    """A submission's page: status and progress, verdict, per-system table, plots, log, provenance."""
    return render(
        "submission.html.j2", frame, page=page, current_board=(page.slug, page.track, page.phase)
    )


def render_status(page: StatusPage, frame: Frame) -> str:
    """The organizer's status page: queue, running evaluations, workers, failures."""
    return render("organizer.html.j2", frame, page=page)


def render_result_sets(page: ResultSetsPage, frame: Frame) -> str:
    """A phase's result sets with promote/publish actions and the diff of two of them."""
    return render("result_sets.html.j2", frame, page=page)


def render_publish_confirmation(page: ResultSetsPage, frame: Frame) -> str:
    """The page between the Publish button and publishing: what becomes visible, and the
    button that does it."""
    official = next((s for s in page.sets if s.official), None)
    return render("publish.html.j2", frame, page=page, official=official)


def render_me(page: MePage, frame: Frame, *, version: str = "") -> str:
    """The participant's page: quota and upload forms, their submissions, downloads."""
    live = sum(1 for s in page.submissions if s.state in ("queued", "running"))
    return render("me.html.j2", frame, page=page, live_active=live, version=version)


def render_sign_in(frame: Frame, *, error: str = "", next_url: str = "") -> str:
    return render("sign_in.html.j2", frame, error=error, next_url=next_url)


def render_message(
    frame: Frame,
    *,
    title: str,
    detail: str,
    status: int = 200,
    link_url: str = "",
    link_text: str = "",
) -> str:
    """A short page for errors (404, 403) and confirmations."""
    return render(
        "message.html.j2",
        frame,
        title=title,
        detail=detail,
        status=status,
        link_url=link_url,
        link_text=link_text,
    )


def render_overview(page: OverviewPage, frame: Frame) -> str:
    """The competition's front page: tasks, scoring, timeline, rules, data, how to take part."""
    return render("overview.html.j2", frame, page=page)


def render_competitions(listed: CompetitionList, frame: Frame) -> str:
    """The server's front page when it hosts several competitions: each with its tracks, the
    phases open now and the next deadline."""
    return render("competitions.html.j2", frame, listed=listed)


def render_home(frame: Frame) -> str:
    """The front page when no board can be shown (no competition loaded)."""
    return render("home.html.j2", frame, boards=frame.boards)
