"""The pages on a real service (SQLite, migrations, the 2021 competition, the real CHEM evaluator):
upload through the form, watch the result appear, plots, visibility in HTML, sign-in sessions,
CSRF, the organizer pages and their actions. Every HTML response passes the checker."""

from __future__ import annotations

import dataclasses
import io
import re

import pytest
from conftest import AJOO, Site, csrf_of, valid_page
from PIL import Image

from server.db.models import Evaluation, Phase, PlotImage, QuotaCounter
from server.evaluation.run import evaluate
from server.plots import data as plot_data
from server.queue.capabilities import Capabilities
from server.queue.worker import Worker
from server.services.audit import SYSTEM
from server.services.phases import update_phase
from server.web import queries, routes
from simulators.bundle import default_bundle_path, load_bundle
from simulators.chem.loss import deviation_start_index, j_dev

BAD_CSV = b"ID,System,U1\n1!,system_01,0.5\n"
BOARD = "/c/lbd2021/tracks/chem/phases/validation"
# per-system means of Ajoo's file on the validation systems, ACCEPTANCE.md
AJOO_VALIDATION = {
    "system_01": "0.1303",
    "system_03": "0.1180",
    "system_05": "0.0622",
    "system_07": "0.0808",
    "system_09": "0.0695",
    "system_11": "0.0440",
}


def upload(client, track: str, phase: str, data: bytes, name: str = "submission.csv"):  # type: ignore[no-untyped-def]
    csrf = csrf_of(client.get("/me").text)
    return client.post(
        f"/me/tracks/{track}/phases/{phase}/submissions",
        data={"csrf": csrf},
        files={"file": (name, data, "text/csv")},
    )


def submitted(response) -> int:  # type: ignore[no-untyped-def]
    assert response.status_code == 303, response.text[:2000]
    match = re.fullmatch(r"/submissions/(\d+)", response.headers["location"])
    assert match
    return int(match.group(1))


def numbers(html: str) -> list[str]:
    return re.findall(r"\b\d+\.\d{3,}\b", html)


def test_upload_evaluate_and_see_it_everywhere(site: Site) -> None:
    alice = site.client("alice")
    sid = submitted(upload(alice, "chem", "validation", AJOO.read_bytes()))
    queued = valid_page(alice.get(f"/submissions/{sid}"))
    assert 'class="state">queued' in queued
    assert 'data-live-active="1"' in queued
    progress = alice.get(f"/submissions/{sid}/progress.json").json()
    assert progress["state"] == "queued"
    assert progress["reload"] is False

    assert site.run_queue() == 1
    progress = alice.get(f"/submissions/{sid}/progress.json").json()
    assert progress["state"] == "done"
    assert progress["done"] == progress["total"] == 300
    assert progress["reload"] is True

    page = valid_page(alice.get(f"/submissions/{sid}"))
    assert 'id="score">0.0841<' in page  # ACCEPTANCE.md: Ajoo validation 0.084143
    assert 'id="verdict">scored<' in page
    for system, printed in AJOO_VALIDATION.items():
        assert re.search(rf'<th scope="row">{system}</th><td class="num">{printed}</td>', page)
    assert 'id="provenance"' in page  # the team sees its provenance
    plots = re.findall(
        r'<img class="plot" src="([^"]+)" alt="[^"]+" width="(\d+)" height="(\d+)"', page
    )
    # the distribution, the controls and the worst instance of each system
    assert [u.split("/")[-1].split("?")[0] for u, _, _ in plots] == [
        "distribution.png",
        "controls.png",
        *["instance.png"] * 6,
    ]
    with site.ctx.db.read() as session:  # drawn by the worker, served from what it stored
        assert session.query(PlotImage).count() == len(plots)
    for url, width, height in plots:
        response = alice.get(url.replace("&amp;", "&"))
        assert response.status_code == 200
        assert response.headers["content-type"] == "image/png"
        image = Image.open(io.BytesIO(response.content))
        assert image.size == (2 * int(width), 2 * int(height))
    cache = routes._plot_cache(site.ctx)
    rendered = cache.renders
    for url, _, _ in plots:  # cached per result: nothing is drawn again
        assert alice.get(url.replace("&amp;", "&")).status_code == 200
    assert cache.renders == rendered
    svg = alice.get(f"/submissions/{sid}/plots/distribution.svg")
    assert svg.status_code == 200
    assert svg.content.lstrip().startswith(b"<?xml")

    board = valid_page(site.client().get("/c/lbd2021/tracks/chem/phases/validation"))
    row = re.search(r"<tr><td>1</td>.*?</tr>", board)
    assert row is not None
    assert "Team &lt;Alice&gt; &amp; co" in row.group(0)
    assert f'href="/submissions/{sid}"' in row.group(0)
    cells = re.findall(r'<td class="num">([^<]*)</td>', row.group(0))
    assert cells[:7] == ["0.0841", *AJOO_VALIDATION.values()]
    # the front page is the overview; its CHEM validation leaders are this board's first rows
    overview = valid_page(site.client().get("/"))
    leaders = re.search(r'<table class="phases" id="phases-chem">.*?</table>', overview, re.S)
    assert leaders is not None
    assert re.search(r"<li><span class=\"team-name\">Team &lt;Alice&gt; &amp; co</span> "
                     r'<span class="num">0.0841</span></li>', leaders.group(0))  # fmt: skip

    # another team sees the public part: scores and plots, but no file, log or provenance
    bob = site.client("bob")
    public = valid_page(bob.get(f"/submissions/{sid}"))
    assert 'id="score">0.0841<' in public
    assert 'id="provenance"' not in public
    assert "submission.csv" not in public
    assert bob.get(plots[0][0]).status_code == 200


def test_pick_an_instance_to_plot(site: Site) -> None:
    alice = site.client("alice")
    sid = submitted(upload(alice, "chem", "validation", AJOO.read_bytes()))
    site.run_queue()
    bundle = load_bundle(default_bundle_path())
    wanted = bundle.chem.instances_for("validation")[17].id
    page = valid_page(alice.get(f"/submissions/{sid}", params={"instance": wanted}))
    plots = re.findall(r'<img class="plot" src="([^"]+)"', page)
    assert len(plots) == 3  # the two plots of every instance and the one picked
    assert plots[2] == f"/submissions/{sid}/plots/instance.png?item={wanted.replace('!', '%21')}"
    picked = alice.get(plots[2])  # not among the stored ones: drawn on request
    assert picked.status_code == 200
    assert Image.open(io.BytesIO(picked.content)).size == (2300, 840)
    assert f'<option value="{wanted}" selected>' in page
    assert (
        alice.get(f"/submissions/{sid}/plots/instance.png", params={"item": "nope"}).status_code
        == 404
    )
    assert alice.get(f"/submissions/{sid}/plots/grid.png").status_code == 404  # a ROBO plot
    assert alice.get(f"/submissions/{sid}/plots/distribution.gif").status_code == 404


def test_plotted_curves_are_the_scored_ones(site: Site) -> None:
    """The Y(t) an instance plot draws is the recorded curve on the scorer's fine grid: J_dev
    recomputed from it is the J_dev that was scored; the distribution plot's terms are the
    recorded ones."""
    sid = submitted(upload(site.client("alice"), "chem", "validation", AJOO.read_bytes()))
    site.run_queue()
    bundle = load_bundle(default_bundle_path())
    grid = plot_data.chem_grid(bundle.chem)
    i0 = deviation_start_index(grid)
    with site.recorded_items(sid) as rows:
        assert len(rows) == 300
        for row in rows[::37]:
            trace = plot_data.chem_trace(bundle, row, with_curve=True)
            assert trace.y is not None
            assert trace.y.shape == grid.shape == (1901,)
            assert trace.target == bundle.chem.instance_by_id[row.item].target
            assert j_dev(trace.y, trace.target, grid, i0) == pytest.approx(trace.j_dev, rel=1e-9)
            assert trace.j_dev + trace.j_ctrl == pytest.approx(row.score, rel=1e-12)


def test_hidden_final_phase_never_shows_scores_until_published(site: Site) -> None:
    alice, bob, anon, olga = (
        site.client("alice"),
        site.client("bob"),
        site.client(),
        site.client("olga"),
    )
    sid = submitted(upload(alice, "chem", "final", AJOO.read_bytes()))
    site.run_queue()
    for viewer in (alice, bob, anon):
        board = valid_page(viewer.get("/c/lbd2021/tracks/chem/phases/final"))
        assert "Scores are hidden" in board
        assert numbers(board) == []
        assert 'id="board"' not in board
        assert f'href="/submissions/{sid}"' not in board
    own = valid_page(alice.get(f"/submissions/{sid}"))
    assert 'id="score" class="tag">hidden' in own
    assert numbers(own) == []
    assert 'class="plot"' not in own
    assert alice.get(f"/submissions/{sid}/plots/distribution.png").status_code == 404
    assert bob.get(f"/submissions/{sid}").status_code == 404
    assert anon.get(f"/submissions/{sid}").status_code == 404
    me = valid_page(alice.get("/me"))
    row = re.search(rf'<a href="/submissions/{sid}">{sid}</a>.*?</tr>', me)
    assert row is not None
    assert "hidden" in row.group(0)
    assert numbers(row.group(0)) == []
    # the JSON the page polls leaks nothing either
    assert "score" not in alice.get(f"/submissions/{sid}/progress.json").text

    organizer_view = valid_page(olga.get("/c/lbd2021/tracks/chem/phases/final"))
    assert ">0.0890<" in organizer_view  # ACCEPTANCE.md: Ajoo final 0.08900573360205216
    assert "because you are an organizer" in organizer_view

    sets = valid_page(olga.get("/c/lbd2021/organizer/tracks/chem/phases/final/result-sets"))
    # the Publish button leads to a confirmation page; a POST without the confirmation only
    # leads there too, and changes nothing
    assert 'href="/c/lbd2021/organizer/tracks/chem/phases/final/result-sets/publish"' in sets
    unconfirmed = olga.post(
        "/c/lbd2021/organizer/tracks/chem/phases/final/result-sets/publish",
        data={"csrf": csrf_of(sets)},
    )
    assert unconfirmed.status_code == 303
    assert (
        unconfirmed.headers["location"]
        == "/c/lbd2021/organizer/tracks/chem/phases/final/result-sets/publish"
    )
    assert "Scores are hidden" in valid_page(anon.get("/c/lbd2021/tracks/chem/phases/final"))
    confirm = valid_page(olga.get(unconfirmed.headers["location"]))
    assert "This cannot be undone." in confirm
    published = olga.post(
        "/c/lbd2021/organizer/tracks/chem/phases/final/result-sets/publish",
        data={"csrf": csrf_of(confirm), "confirm": "yes"},
    )
    assert published.status_code == 303
    after = valid_page(olga.get(published.headers["location"]))
    assert re.search(
        r'<p class="notice" role="status" id="flash">Published: participants now see', after
    )
    # shown once: the next view of the page has no message left
    assert 'id="flash"' not in valid_page(olga.get(published.headers["location"]))
    board = valid_page(anon.get("/c/lbd2021/tracks/chem/phases/final"))
    assert ">0.0890<" in board
    assert 'id="score">0.0890<' in valid_page(alice.get(f"/submissions/{sid}"))


def test_bad_upload_shows_the_api_problem_and_costs_nothing(site: Site) -> None:
    alice = site.client("alice")
    response = upload(alice, "chem", "validation", BAD_CSV, "bad<file>.csv")
    api = site.api().post(
        "/api/v1/phases/1/submissions",
        headers={"Authorization": f"Bearer {site.tokens['alice']}"},
        files={"file": ("bad<file>.csv", BAD_CSV, "text/csv")},
    )
    problem = api.json()
    assert response.status_code == api.status_code == 422
    html = valid_page(response)
    shown = re.search(
        r'<div class="problem" role="alert" id="upload-problem">(.*?)</div>', html, re.S
    )
    assert shown is not None
    assert f"<code>{problem['code']}</code>" in shown.group(1)
    escaped = problem["detail"].replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    assert escaped.replace('"', "&#34;").replace("'", "&#39;") in shown.group(1)
    assert "cost no quota" in shown.group(1)
    with site.ctx.db.read() as session:
        assert session.query(Evaluation).count() == 0
        assert all(c.used == 0 for c in session.query(QuotaCounter).all())
    assert "0 of 0" not in html
    assert "100 of 100 uploads left" in html


def test_upload_to_an_unknown_phase_is_not_found_and_stores_nothing(site: Site) -> None:
    response = upload(site.client("alice"), "chem", "no-such-phase", AJOO.read_bytes())
    assert response.status_code == 404
    assert "There is no such phase here." in valid_page(response)
    with site.ctx.db.read() as session:
        assert session.query(Evaluation).count() == 0


def test_sessions_and_csrf(site: Site) -> None:
    anon = site.client()
    assert anon.get("/me").status_code == 303
    assert anon.get("/me").headers["location"] == "/sign-in?next=%2Fme"
    wrong = anon.post("/sign-in", data={"token": "lbd_nope"})
    assert wrong.status_code == 401
    assert "not valid" in valid_page(wrong)
    evil = anon.post("/sign-in", data={"token": site.tokens["bob"], "next": "//evil.example/x"})
    assert evil.headers["location"] == "/me"

    alice = site.client("alice")
    cookie = alice.cookies["lbd_session"]
    assert cookie != site.tokens["alice"]  # a session token, not the API token
    me = valid_page(alice.get("/me"))
    assert "Team &lt;Alice&gt; &amp; co" in me
    no_csrf = alice.post(
        "/me/tracks/chem/phases/validation/submissions",
        files={"file": ("s.csv", AJOO.read_bytes(), "text/csv")},
    )
    assert no_csrf.status_code == 403
    forged = alice.post(
        "/me/tracks/chem/phases/validation/submissions",
        data={"csrf": "0" * 64},
        files={"file": ("s.csv", AJOO.read_bytes(), "text/csv")},
    )
    assert forged.status_code == 403
    with site.ctx.db.read() as session:
        assert session.query(Evaluation).count() == 0

    out = alice.post("/sign-out", data={"csrf": csrf_of(me)})
    assert out.status_code == 303
    # the session token is revoked server-side, not only forgotten by this browser
    replay = site.client()
    replay.cookies.set("lbd_session", cookie)
    assert replay.get("/me").status_code == 303
    # the API token still works
    assert (
        site.api()
        .get("/api/v1/me", headers={"Authorization": f"Bearer {site.tokens['alice']}"})
        .status_code
        == 200
    )


def test_organizer_pages(site: Site) -> None:
    assert site.client().get("/organizer").status_code == 303
    assert site.client("alice").get("/organizer").status_code == 403
    alice, olga = site.client("alice"), site.client("olga")
    first = submitted(upload(alice, "chem", "validation", AJOO.read_bytes()))
    submitted(upload(alice, "chem", "validation", AJOO.read_bytes()))
    status = valid_page(olga.get("/organizer"))
    assert 'id="queue-depth">2<' in status
    assert f'href="/submissions/{first}"' in status
    assert site.run_queue() == 2
    status = valid_page(olga.get("/organizer"))
    assert 'id="queue-depth">0<' in status
    assert "test-worker" in status
    assert olga.get("/organizer/status.json").json()["version"]

    # a rerun from the page into a new result set: identical scores, an empty diff, promote it
    page = valid_page(olga.get("/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets"))
    started = olga.post(
        "/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets/rerun",
        data={"csrf": csrf_of(page)},
    )
    assert started.status_code == 303
    notice = valid_page(olga.get(started.headers["location"]))
    found = re.search(r"Result set (\d+) created with 2 evaluations queued", notice)
    assert found, notice
    rerun_id = int(found.group(1))
    with site.ctx.db.read() as session:
        phase = session.get(Phase, 1)
        assert phase is not None
        assert (phase.track.name, phase.name) == ("chem", "validation")
        official = queries.official(session, 1)
        assert official is not None
        assert official.id != rerun_id  # untouched until promoted
    assert site.run_queue() == 2
    page = valid_page(olga.get("/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets"))
    assert f'<td class="num">{rerun_id}</td>' in page
    assert 'id="diff-empty"' in page
    promoted = olga.post(
        "/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets/promote",
        data={"csrf": csrf_of(page), "result_set": str(rerun_id)},
    )
    assert promoted.status_code == 303
    after = valid_page(olga.get(promoted.headers["location"]))
    assert f"Result set {rerun_id} is now official." in after
    with site.ctx.db.read() as session:
        official = queries.official(session, 1)
        assert official is not None
        assert official.id == rerun_id
    board = valid_page(site.client().get("/c/lbd2021/tracks/chem/phases/validation"))
    assert ">0.0841<" in board
    # participants cannot act as organizers even with a valid form token
    me = alice.get("/me").text
    assert (
        alice.post(
            "/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets/publish",
            data={"csrf": csrf_of(me)},
        ).status_code
        == 403
    )


def test_a_rerun_that_changes_scores_shows_its_diff_and_promoting_it_changes_the_board(
    site: Site,
) -> None:
    alice, bob, olga = site.client("alice"), site.client("bob"), site.client("olga")
    submitted(upload(alice, "chem", "validation", AJOO.read_bytes()))
    bundle = load_bundle(default_bundle_path())
    template = (bundle.chem.starter_kit_dir / "submission_template.csv").read_bytes()
    submitted(upload(bob, "chem", "validation", template))  # zero controls: 0.9453
    site.run_queue()
    page = valid_page(olga.get("/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets"))
    started = olga.post(
        "/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets/rerun",
        data={"csrf": csrf_of(page)},
    )
    found = re.search(
        r"Result set (\d+) created", valid_page(olga.get(started.headers["location"]))
    )
    assert found
    rerun_id = int(found.group(1))

    def one_worse(job, progress, should_stop):  # type: ignore[no-untyped-def]
        """The rerun's evaluator scores Ajoo's file one point worse (a changed evaluator)."""
        outcome = evaluate(job, progress=progress, should_stop=should_stop)
        if outcome.score is not None and outcome.score < 0.5:
            return dataclasses.replace(outcome, score=outcome.score + 1.0)
        return outcome

    changed = Worker(
        site.ctx.db, site.settings, Capabilities(None, "tests"), worker_id="w2", evaluate=one_worse
    )
    changed.register()
    assert changed.process() is not None
    assert changed.process() is not None
    page = valid_page(olga.get("/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets"))
    diff = re.search(r'<table id="diff".*?</table>', page, re.S)
    assert diff is not None, page
    assert re.search(rf"Rank and score changes from set \d+ to set {rerun_id}<", diff.group(0))
    lines = dict(re.findall(r'<th scope="row">([^<]+)</th>(.*?)</tr>', diff.group(0)))
    cell = r'<td class="num"(?: title="([^"]*)")?>([^<]*)</td>'
    numbers_of = {t: [v for _, v in re.findall(cell, c)] for t, c in lines.items()}
    # printed as the board prints them (4 decimals for CHEM), the exact value in the title
    assert numbers_of == {
        "Team &lt;Alice&gt; &amp; co": ["1", "2", "-1", "0.0841", "1.0841"],
        "bobcats": ["2", "1", "+1", "0.9453", "0.9453"],
    }
    exact = [t for t, _ in re.findall(cell, lines["Team &lt;Alice&gt; &amp; co"]) if t]
    assert [float(t) for t in exact] == pytest.approx([0.0841433490361742, 1.0841433490361742])
    # the official board is untouched until the rerun is promoted (and then changes at once)
    anon = site.client()
    first = re.search(r"<tr><td>1</td><th[^>]*>.*?</th>", valid_page(anon.get(BOARD)))
    assert first is not None
    assert "Alice" in first.group(0)
    promoted = olga.post(
        "/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets/promote",
        data={"csrf": csrf_of(page), "result_set": str(rerun_id)},
    )
    assert promoted.status_code == 303
    first = re.search(r"<tr><td>1</td><th[^>]*>.*?</th>", valid_page(anon.get(BOARD)))
    assert first is not None
    assert "bobcats" in first.group(0)


def test_parse_warnings_show_on_the_team_s_submission_page_only(site: Site) -> None:
    """The starter kit's template leaves every U empty: accepted with the parser's warning (empty
    values count as 0), scored as the zero control (ACCEPTANCE.md: validation 0.945252)."""
    alice, bob = site.client("alice"), site.client("bob")
    bundle = load_bundle(default_bundle_path())
    template = (bundle.chem.starter_kit_dir / "submission_template.csv").read_bytes()
    sid = submitted(upload(alice, "chem", "validation", template, "template.csv"))
    site.run_queue()
    page = valid_page(alice.get(f"/submissions/{sid}"))
    assert 'id="verdict">scored<' in page
    assert 'id="score">0.9453<' in page
    warnings = re.search(r'<ul id="warnings" class="plain">(.*?)</ul>', page, re.S)
    assert warnings is not None
    empty = re.search(
        r"<li class=\"warning\"><code>chem.empty_value</code>: (.*?)</li>", warnings.group(1)
    )
    assert empty is not None, warnings.group(1)
    # 300 rows of this phase's instances and 300 of the other's, 8 empty U each
    assert empty.group(1).startswith("4800 empty U value(s) count as 0")
    assert "(4800 times)" in empty.group(1)
    assert "— file template.csv, line 2, column U1" in empty.group(1)
    assert 'id="warnings"' not in valid_page(bob.get(f"/submissions/{sid}"))


def test_me_page_quota_next_slot_and_downloads(site: Site) -> None:
    with site.ctx.db.write() as session:
        phase = session.get(Phase, 1)
        assert phase is not None
        update_phase(session, phase, {"quota": 1}, SYSTEM)
    alice = site.client("alice")
    before = valid_page(alice.get("/me"))
    quota = re.search(r'<table id="quota">.*?</table>', before, re.S)
    assert quota is not None
    row = re.search(r'<th scope="row">CHEM · validation</th>.*?</tr>', quota.group(0))
    assert row is not None
    assert re.findall(r'<td class="num">([^<]*)</td>', row.group(0)) == ["0", "1"]
    assert row.group(0).endswith('<td class="wrap">now</td></tr>')
    assert "1 of 1 uploads left" in before

    submitted(upload(alice, "chem", "validation", AJOO.read_bytes()))
    after = valid_page(alice.get("/me"))
    row = re.search(r'<th scope="row">CHEM · validation</th>.*?</tr>', after)
    assert row is not None
    assert re.findall(r'<td class="num">([^<]*)</td>', row.group(0)) == ["1", "1"]
    assert "none left in this phase" in row.group(0)
    assert '<option value="chem/validation"' not in after  # not offered in the upload form
    # posting anyway (an old tab): the API's quota problem, nothing stored
    refused = alice.post(
        "/me/tracks/chem/phases/validation/submissions",
        data={"csrf": csrf_of(after)},
        files={"file": ("again.csv", AJOO.read_bytes(), "text/csv")},
    )
    assert refused.status_code == 429
    problem = re.search(r'id="upload-problem">(.*?)</div>', valid_page(refused), re.S)
    assert problem is not None
    assert "the team has used all 1 uploads of this phase" in problem.group(1)

    links = re.findall(r'<a href="([^"]+/downloads/([^"]+))" download>', after)
    names = {name for _, name in links}
    assert "submission_template.csv" in names
    assert len(links) >= 2
    for url, name in links:
        response = alice.get(url)
        assert response.status_code == 200, (name, response.text[:300])
        assert len(response.content) > 100


def test_organizer_sees_the_running_evaluation_its_worker_lease_and_the_oldest_waiting(
    site: Site,
) -> None:
    alice, olga = site.client("alice"), site.client("olga")
    first = submitted(upload(alice, "chem", "validation", AJOO.read_bytes()))
    second = submitted(upload(alice, "chem", "validation", AJOO.read_bytes()))
    seen: list[str] = []

    def look_while_running(job, progress, should_stop):  # type: ignore[no-untyped-def]
        seen.append(valid_page(olga.get("/organizer")))
        return evaluate(job, progress=progress, should_stop=should_stop)

    worker = Worker(
        site.ctx.db,
        site.settings,
        Capabilities(None, "tests: CHEM only"),
        worker_id="worker-under-watch",
        evaluate=look_while_running,
    )
    worker.register()
    assert worker.process() is not None
    status = seen[0]
    running = re.search(r'<table id="running".*?</table>', status, re.S)
    assert running is not None
    row = re.search(rf'<a href="/submissions/{first}">{first}</a>.*?</tr>', running.group(0))
    assert row is not None
    assert '<td class="wrap-any">worker-under-watch</td>' in row.group(0)
    lease = re.search(r'<time datetime="[^"]+">in (\d+) s</time>', row.group(0))
    assert lease is not None  # the lease expires within the configured lease time
    assert 0 < int(lease.group(1)) <= site.settings.lease_seconds
    assert 'id="queue-depth">1<' in status
    assert 'id="running-count">1<' in status
    assert re.search(r'id="oldest-waiting">\d+ s<', status)
    waiting = re.search(r'<table id="waiting".*?</table>', status, re.S)
    assert waiting is not None
    assert f'<a href="/submissions/{second}">{second}</a>' in waiting.group(0)


def test_static_assets_and_unknown_pages(site: Site) -> None:
    anon = site.client()
    page = anon.get("/c/lbd2021/tracks/robo/phases/validation")
    css = re.search(r'href="(/static/lbd\.css\?v=[0-9a-f]{16})"', page.text)
    js = re.search(r'src="(/static/lbd\.js\?v=[0-9a-f]{16})"', page.text)
    assert css
    assert js
    assert anon.get(css.group(1)).headers["content-type"].startswith("text/css")
    assert anon.get(js.group(1)).headers["content-type"].startswith("text/javascript")
    assert anon.get("/static/../server/app.py").status_code == 404
    assert anon.get("/static/app.py").status_code == 404
    assert "Content-Security-Policy" in page.headers
    missing = anon.get("/c/lbd2021/tracks/nope/phases/validation")
    assert missing.status_code == 404
    valid_page(missing)
    assert anon.get("/submissions/999").status_code == 404
    assert "No scored submissions yet" in valid_page(page)


@pytest.mark.parametrize("path", ["/", "/c/lbd2021/tracks/chem/phases/final", "/sign-in"])
def test_anonymous_pages_are_valid(site: Site, path: str) -> None:
    valid_page(site.client().get(path))


def test_the_overview_says_what_to_do_and_how(site: Site) -> None:
    """The front page: each track's task and formula, the phases with what is public when, the
    rules with the phase's figures, the data downloadable without signing in, and how to submit
    (form, CLI, HTTP) with this site's address and the phases' API ids."""
    anon = site.client()
    page = valid_page(anon.get("/"))
    for track in ("chem", "robo"):
        assert f'<section id="track-{track}"' in page
    assert "<var>J</var><sub>dev</sub> = √(" in page  # the CHEM formula
    assert "(dev ⁄ <var>d</var><sub>LQR</sub>)" in page  # the ROBO loss
    assert "300 instances of 6 systems" in page
    assert "240 trajectories of 12 robots" in page
    assert "hidden until the organizers publish the final ranking" in page
    assert "public as soon as computed" in page
    assert "the best scored submission" in page
    assert "the last scored submission" in page
    rules = re.search(r'<dl class="kv rules" id="rules-robo">(.*?)</dl>', page, re.S)
    assert rules is not None
    for words in ("within 16 s", "within 80 ms", "10 late answers in a row", "without network",
                  "Python 3.8 with the 2021 competition", "python:3.8*"):  # fmt: skip
        assert words in rules.group(1), words
    assert "no score yet" in page  # ROBO validation has no scored submission
    downloads = re.findall(
        r'<a href="(/api/v1/competitions/[^"]+/downloads/[^"]+)" download>', page
    )
    assert {u.rsplit("/", 1)[1] for u in downloads} >= {"submission_template.csv", "controller.py"}
    for url in downloads:
        if url.endswith((".csv", ".py")):
            assert anon.get(url).status_code == 200  # no sign-in needed
    assert "export LBD_URL=http://testserver" in page
    with site.ctx.db.read() as session:
        ids = {(p.track.name, p.name): p.id for p in session.query(Phase).all()}
    assert f"http://testserver/api/v1/phases/{ids['robo', 'final']}/submissions" in page
    assert 'href="/sign-in">sign in</a>' in page
    signed_in = valid_page(site.client("alice").get("/"))
    assert "you are signed in" in signed_in
    assert "Sign out" in signed_in
