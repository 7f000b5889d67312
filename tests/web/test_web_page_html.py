"""Every page renders valid, accessible HTML from view data, escapes what users chose, and a hidden
board carries no score at all."""

from __future__ import annotations

import dataclasses
import re

import page_fixtures as fx
import pytest
from htmlcheck import check_html

from leaderboard import pages
from leaderboard.organizer_page import DiffLine
from leaderboard.participant_page import Problem
from simulators.bundle import default_bundle_path, load_bundle

RENDERERS = {
    "board-robo": lambda: pages.render_board(fx.robo_board(), fx.frame()),
    "board-robo-signed-in": lambda: pages.render_board(fx.robo_board(), fx.frame(fx.participant())),
    "board-chem": lambda: pages.render_board(
        fx.chem_board(tuple(s.name for s in load_bundle(default_bundle_path()).chem.systems_for("validation"))),
        fx.frame(),
    ),
    "board-empty": lambda: pages.render_board(fx.robo_board(0), fx.frame()),
    "board-hidden": lambda: pages.render_board(fx.robo_board().hide("Final scores are hidden."), fx.frame()),
    "board-search-none": lambda: pages.render_board(fx.robo_board().search("nobody"), fx.frame()),
    "board-live": lambda: pages.render_board(fx.robo_board(active=2), fx.frame()),
    "submission-done": lambda: pages.render_submission(fx.submission_page(), fx.frame(fx.participant())),
    "submission-public": lambda: pages.render_submission(
        fx.submission_page(private=False, verdict="scored", message=""), fx.frame()
    ),
    "submission-running": lambda: pages.render_submission(
        fx.submission_page(state="running", done=137, verdict=None, plots=()), fx.frame()
    ),
    "submission-queued": lambda: pages.render_submission(
        fx.submission_page(state="queued", done=0, total=0, verdict=None, queue_position=3), fx.frame()
    ),
    "submission-hidden": lambda: pages.render_submission(
        fx.submission_page(score=None, score_hidden=True, hidden_message="until published"), fx.frame()
    ),
    "organizer": lambda: pages.render_status(fx.status_page(), fx.frame(fx.organizer())),
    "result-sets-empty-diff": lambda: pages.render_result_sets(fx.result_sets_page(), fx.frame(fx.organizer())),
    "result-sets-diff": lambda: pages.render_result_sets(
        fx.result_sets_page(
            (
                DiffLine(fx.HOSTILE, 1, 2, 1.0, 1.5),
                DiffLine("new", None, 1, None, 0.5),
            )
        ),
        fx.frame(fx.organizer()),
    ),
    "me": lambda: pages.render_me(fx.me_page(), fx.frame(fx.participant())),
    "me-problem": lambda: pages.render_me(
        fx.me_page(Problem("Bad upload", "column U9 <unknown>", "chem_header", 422, "line 1")),
        fx.frame(fx.participant()),
    ),
    "sign-in": lambda: pages.render_sign_in(fx.frame(), error="That token <is> not valid."),
    "message": lambda: pages.render_message(fx.frame(), title="Not found", detail=fx.HOSTILE, status=404),
    "home": lambda: pages.render_home(fx.frame()),
    "overview": lambda: pages.render_overview(fx.overview_page(), fx.frame()),
    "overview-signed-in": lambda: pages.render_overview(fx.overview_page(True), fx.frame(fx.participant())),
    "publish": lambda: pages.render_publish_confirmation(fx.result_sets_page(), fx.frame(fx.organizer())),
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(RENDERERS))
def test_page_is_valid_accessible_html(name: str) -> None:
    html = RENDERERS[name]()
    assert check_html(html) == []


@pytest.mark.parametrize("name", sorted(RENDERERS))
def test_user_text_is_escaped(name: str) -> None:
    html = RENDERERS[name]()
    assert "<script>alert" not in html
    assert "<b>late</b>" not in html
    assert "<is>" not in html
    assert "<unknown>" not in html
    # the only scripts are our own external file
    assert re.findall(r"<script\b[^>]*>", html) == [
        f'<script src="{pages.static_url("lbd.js")}" defer>'
    ]


def test_checker_catches_what_it_claims() -> None:
    """The checker is only worth something if it fails on broken pages."""
    ok = pages.render_sign_in(fx.frame())
    assert check_html(ok) == []
    broken = {
        "unlabelled": ok.replace('<label for="token">API token</label>', ""),
        "dup id": ok.replace('id="token"', 'id="main"'),
        "no scope": pages.render_board(fx.robo_board(), fx.frame()).replace('scope="col"', "", 1),
        "unclosed": ok.replace("</form>", "", 1),
        "no alt": ok.replace("<h1>", '<h1><img src="x.png">'),
        "inline js": ok.replace("<h1>", '<h1 onclick="x()">'),
        "no lang": ok.replace('<html lang="en">', "<html>"),
        "dangling ref": ok.replace('for="token"', 'for="tokn"'),
    }
    for what, html in broken.items():
        assert check_html(html), what


def _numbers(html: str) -> list[str]:
    return re.findall(r"\b\d+\.\d{3,}\b", html)


def test_hidden_board_shows_no_scores_and_says_so() -> None:
    board = fx.robo_board()
    shown = pages.render_board(board, fx.frame())
    assert "1.250" in shown
    assert _numbers(shown)
    hidden = pages.render_board(board.hide("Final scores are hidden until published."), fx.frame())
    assert "Final scores are hidden until published." in hidden
    assert "Scores are hidden" in hidden
    assert _numbers(hidden) == []
    assert "<table" not in hidden
    assert "team-0000" not in hidden


def test_board_rows_in_rank_order_with_ties_and_missing() -> None:
    html = pages.render_board(fx.robo_board(5), fx.frame())
    body = html[html.index("<tbody>") : html.index("</tbody>")]
    ranks = re.findall(r"<tr><td>(\d*)</td>", body)
    assert ranks == ["1", "2", "3", "4", "4"]
    assert body.count("—") == 1  # the missing butterfly mean of row 3
    assert 'href="/submissions/100"' in body
    assert "&lt;script&gt;alert(&#34;x&#34;)&lt;/script&gt;&amp;&#34;&#39;" in body


def test_search_without_javascript_filters_rows() -> None:
    board = fx.robo_board(30).search("TEAM-0001")
    html = pages.render_board(board, fx.frame())
    teams = re.findall(r'<a href="/submissions/\d+">([^<]+)</a>', html)
    assert teams == [f"team-{i:05d}" for i in range(10, 20)]
    assert "10 of 30 teams" in html
    assert 'value="TEAM-0001"' in html


def test_precision_is_the_tracks() -> None:
    bundle = load_bundle(default_bundle_path())
    chem = pages.render_board(
        fx.chem_board(tuple(s.name for s in bundle.chem.systems_for("validation"))), fx.frame()
    )
    assert ">0.0841<" in chem
    assert ">0.9453<" in chem
    robo = pages.render_board(fx.robo_board(), fx.frame())
    assert ">1.250<" in robo


def test_submission_private_parts_only_when_private() -> None:
    private = pages.render_submission(fx.submission_page(), fx.frame(fx.participant()))
    for marker in ('id="log-tail"', 'id="provenance"', 'id="warnings"', "controller&lt;1&gt;.zip"):
        assert marker in private
    public = pages.render_submission(fx.submission_page(private=False), fx.frame())
    for marker in (
        'id="log-tail"',
        'id="provenance"',
        'id="warnings"',
        "controller&lt;1&gt;",
        'id="verdict-where"',
        'id="verdict-message"',
    ):
        assert marker not in public


def test_submission_hidden_score_is_not_in_html() -> None:
    html = pages.render_submission(
        fx.submission_page(score=None, score_hidden=True, systems=(), plots=()), fx.frame()
    )
    assert 'id="score" class="tag">hidden' in html
    assert "12.500" not in html


def test_running_submission_has_live_progress_and_no_plots() -> None:
    html = pages.render_submission(
        fx.submission_page(state="running", done=137, verdict=None), fx.frame()
    )
    assert re.search(r'<progress id="progress-bar"[^>]*max="240" value="137"', html)
    assert "137/240 trajectories" in html
    assert 'data-live-active="1"' in html
    assert 'class="plot"' not in html


def test_organizer_page_shows_queue_workers_and_failures() -> None:
    html = pages.render_status(fx.status_page(), fx.frame(fx.organizer()))
    assert 'id="queue-depth">3<' in html
    assert 'id="oldest-waiting">12 min<' in html
    assert "in 25 s" in html  # lease expiry relative to now
    assert "host:123" in html
    assert "137/240" in html
    assert re.search(r"<th scope=\"row\">timeout</th><td class=\"num\">2</td>", html)


def test_result_sets_page_has_actions_with_csrf() -> None:
    html = pages.render_result_sets(fx.result_sets_page(), fx.frame(fx.organizer()))
    assert html.count('name="csrf" value="' + "c" * 64 + '"') >= 3  # sign-out, promote, publish
    assert "/c/lbd2021/organizer/tracks/robo/phases/final/result-sets/promote" in html
    assert "/c/lbd2021/organizer/tracks/robo/phases/final/result-sets/publish" in html
    assert 'id="diff-empty"' in html


def test_me_page_has_one_upload_form_with_the_open_phases() -> None:
    html = pages.render_me(fx.me_page(), fx.frame(fx.participant()))
    assert html.count('enctype="multipart/form-data"') == 1
    assert 'action="/me/submissions"' in html
    options = re.findall(
        r'<option value="([^"]+)" data-accept="([^"]+)"[^>]*>([^<]+)</option>', html
    )
    assert options == [("1", ".csv", "CHEM · validation (8 of 10 uploads left)")]
    assert 'value="4"' not in html  # ROBO final is not open: not offered
    # the hidden final score of submission 8 is not shown
    row = re.search(r'<a href="/submissions/8">8</a>.*?</tr>', html)
    assert row is not None
    assert "hidden" in row.group(0)


def test_me_page_shows_progress_counted_rank_and_cancel() -> None:
    page = fx.me_page()
    subs = list(page.submissions)
    subs[0] = dataclasses.replace(subs[0], counted=True, rank=3, ranked=40)
    subs[2] = dataclasses.replace(
        subs[2], done=137, total=240, unit="trajectories", can_cancel=True
    )
    html = pages.render_me(
        dataclasses.replace(page, submissions=tuple(subs)), fx.frame(fx.participant())
    )
    assert check_html(html) == []
    counted = re.search(
        r'<tr class="counted"><td class="num"><a href="/submissions/7">.*?</tr>', html
    )
    assert counted is not None
    assert "counted · rank 3 of 40" in counted.group(0)
    running = re.search(r'<a href="/submissions/9">9</a>.*?</tr>', html, re.S)
    assert running is not None
    assert '<progress max="240" value="137"' in running.group(0)
    assert "137/240 trajectories" in running.group(0)
    assert 'action="/me/submissions/9/cancel"' in running.group(0)
    assert html.count("/cancel") == 1  # only the running one can be cancelled


def test_unknown_image_problem_says_what_metadata_may_name() -> None:
    from sandbox.images import ImagePolicy
    from server.services.errors import InvalidUploadError
    from server.web.participant_view import problem_of

    error = InvalidUploadError(
        "the image 'tensorflow:2.4' named in metadata is not allowed", code="unknown_image"
    )
    problem = problem_of(error, "robo", "validation", ImagePolicy.default())
    assert problem.title == "The file was refused"
    html = pages.render_me(fx.me_page(problem), fx.frame(fx.participant()))
    shown = re.search(
        r'<div class="problem" role="alert" id="upload-problem">(.*?)</div>', html, re.S
    )
    assert shown is not None
    assert "<strong>The file was refused.</strong>" in shown.group(1)
    assert "Unprocessable" not in html
    assert "python:3.8*" in shown.group(1)
    assert "Python 3.8 with the 2021 competition" in shown.group(1)
    assert "r-base:*" in shown.group(1)
    assert "Without a metadata file" in shown.group(1)


def test_unranked_teams_come_last_without_a_rank() -> None:
    bundle = load_bundle(default_bundle_path())
    board = fx.chem_board(tuple(s.name for s in bundle.chem.systems_for("validation")))
    html = pages.render_board(board, fx.frame())
    body = html[html.index("<tbody>") : html.index("</tbody>")]
    rows = re.findall(r"(<tr[^>]*>)<td>([^<]*)</td><th[^>]*>.*?>([^<]+)</a>", body)
    assert rows == [
        ("<tr>", "1", "Ajoo"),
        ("<tr>", "2", "zero"),
        ('<tr class="unranked">', "—", "broken"),
    ]
    assert "1 team has no scored submission yet" in html


def test_long_team_names_carry_the_whole_name_and_the_viewer_s_row_is_marked() -> None:
    long = "A" * 35 + ' <&> "quoted" ' + "Z" * 21  # 70 characters
    assert len(long) == 70
    board = fx.robo_board(4)
    rows = list(board.rows)
    rows[2] = dataclasses.replace(rows[2], team=long)
    board = dataclasses.replace(board, rows=tuple(rows))
    viewer = dataclasses.replace(fx.participant(), team=long)
    html = pages.render_board(board, fx.frame(viewer), mine=pages.my_row(board, long))
    assert check_html(html) == []
    escaped = "A" * 35 + " &lt;&amp;&gt; &#34;quoted&#34; " + "Z" * 21
    assert f'<a href="/submissions/102" title="{escaped}">{escaped}</a>' in html
    marked = re.findall(r'<tr class="mine" id="my-team" aria-current="true"><td>(\d+)</td>', html)
    assert marked == ["3"]
    assert html.count('aria-current="true"') == 1
    assert re.search(r'is ranked <strong>3</strong> of 4\. <a href="#my-team">', html)
    # short names get no title; nobody else's row is marked
    assert 'title="team-00001"' not in html
    anonymous = pages.render_board(board, fx.frame())
    assert 'id="my-team"' not in anonymous


def test_an_unranked_viewer_row_keeps_its_unranked_class() -> None:
    bundle = load_bundle(default_bundle_path())
    board = fx.chem_board(tuple(s.name for s in bundle.chem.systems_for("validation")))
    html = pages.render_board(board, fx.frame(fx.participant()), mine=pages.my_row(board, "broken"))
    assert '<tr class="unranked mine" id="my-team" aria-current="true"><td>—</td>' in html
    assert "has no scored submission yet, so it is not ranked" in html
    assert check_html(html) == []
