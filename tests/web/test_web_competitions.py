"""Many competitions on one server, as the pages show them (issue 14 item 3): lbd2021 and a
generated edition hosted side by side, both listed on ``/`` and by the API, each with its own
pages under ``/c/{slug}/``; uploads through the page form and the API scored by their own bundle;
the boards separate; the URLs of one competition per server still reaching lbd2021; unknown
competitions answered with "not found" pages."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from conftest import AJOO, Site, csrf_of, valid_page
from fastapi.testclient import TestClient
from sqlalchemy import select
from support.acceptance import AJOO_VALIDATION_PINNED

from server.db.models import Evaluation, Phase, Role, Submission
from server.services import accounts
from server.services.audit import SYSTEM
from simulators.bundle import default_bundle_path, load_bundle
from simulators.chem.scoring import score_controls
from simulators.editions.generate import EditionOptions, new_edition

TINY = EditionOptions(
    seed=12, chem_systems=2, robots=3, chem_instances=4, chem_training=1, robo_training=1,
    title="Edition twelve",
)  # fmt: skip
NEW = "edition-12"
OLD_TITLE = "Learning by Doing"


@pytest.fixture(scope="module")
def edition(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("edition") / "e"
    return new_edition(out, load_bundle(default_bundle_path()), TINY).root


@pytest.fixture
def two(site: Site, edition: Path) -> Site:
    """The site with the edition added beside lbd2021 by an organizer, through the API."""
    added = site.api().post(
        "/api/v1/competitions",
        json={"bundle": str(edition)},
        headers={"Authorization": f"Bearer {site.tokens['olga']}"},
    )
    assert added.status_code == 201, added.text
    assert added.json()["slug"] == NEW
    return site


def _ids(site: Site) -> dict[tuple[str, str, str], int]:
    """Phase ids by (competition slug, track, phase)."""
    with site.ctx.db.read() as session:
        return {
            (p.track.competition.slug, p.track.name, p.name): p.id
            for p in session.query(Phase).all()
        }


def _constant(edition: Path, value: str) -> bytes:
    """The edition's submission template with every control set to ``value``."""
    lines = (edition / "chem" / "starter_kit" / "submission_template.csv").read_text().splitlines()
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    for row in rows:
        for i, name in enumerate(header):
            if name.startswith("U"):
                row[i] = value
    return "\n".join([lines[0], *(",".join(r) for r in rows)]).encode() + b"\n"


def _form_upload(client: TestClient, phase_id: int, data: bytes) -> int:
    response = client.post(
        "/me/submissions",
        data={"csrf": csrf_of(client.get("/me").text), "phase": str(phase_id)},
        files={"file": ("s.csv", data, "text/csv")},
    )
    assert response.status_code == 303, response.text
    return int(response.headers["location"].rsplit("/", 1)[1])


def _api_upload(site: Site, user: str, phase_id: int, data: bytes) -> int:
    response = site.api().post(
        f"/api/v1/phases/{phase_id}/submissions",
        headers={"Authorization": f"Bearer {site.tokens[user]}"},
        files={"file": ("s.csv", data, "text/csv")},
    )
    assert response.status_code in (200, 201, 202), response.text
    return int(response.json()["id"])


def _board_links(html: str) -> set[int]:
    """The submissions a board page's table links to."""
    region = re.search(r'<div id="board-region".*?</table>', html, re.S)
    assert region is not None, "no board table"
    return {int(i) for i in re.findall(r'href="/submissions/(\d+)"', region.group(0))}


def test_both_competitions_are_listed_on_the_front_page_and_by_the_api(two: Site) -> None:
    listed = two.api().get("/api/v1/competitions").json()
    assert [c["slug"] for c in listed] == ["lbd2021", NEW]
    front = valid_page(two.client().get("/"))
    cards = re.findall(
        r'<li class="competition-card" id="competition-([^"]+)">(.*?)</li>\n', front, re.S
    )
    assert [slug for slug, _ in cards] == ["lbd2021", NEW]
    old_card, new_card = (card for _, card in cards)
    assert OLD_TITLE in old_card
    assert '<a href="/c/lbd2021/">' in old_card
    assert "Edition twelve" in new_card
    assert f'<a href="/c/{NEW}/">' in new_card
    # open phases link to that competition's own boards; a hidden phase is flagged, no score shown
    assert f'href="/c/{NEW}/tracks/chem/phases/validation"' in new_card
    assert 'href="/c/lbd2021/tracks/chem/phases/validation"' not in new_card
    assert "scores hidden" in new_card  # the final phases (scores on publication)
    assert not re.search(r"\d\.\d{3,}", front)  # the list shows no scores at all
    # the header of the list belongs to no competition: no boards menu of one of them
    assert 'aria-label="Leaderboards"' in front
    assert "/tracks/" not in front.split("<main", 1)[0]

    overview = valid_page(two.client().get(f"/c/{NEW}/"))
    assert "<h1>Edition twelve</h1>" in overview
    header = overview.split("<main", 1)[0]
    assert f'href="/c/{NEW}/tracks/chem/phases/validation"' in header
    assert "/c/lbd2021/" not in header
    old = valid_page(two.client().get("/c/lbd2021/"))
    assert f"<h1>{OLD_TITLE}" in old
    assert f"/c/{NEW}/" not in old


def test_uploads_through_the_form_and_the_api_are_scored_by_their_own_bundle(
    two: Site, edition: Path
) -> None:
    ids = _ids(two)
    old_phase, new_phase = ids["lbd2021", "chem", "validation"], ids[NEW, "chem", "validation"]
    with two.ctx.db.write() as session:
        _, two.tokens["cara"] = accounts.create_user(
            session, "cara", Role.PARTICIPANT, "cara's crew", SYSTEM
        )
    alice, bob, cara = two.client("alice"), two.client("bob"), two.client("cara")
    # /me offers every open phase of both competitions, named with their competition
    options = re.findall(r'<option value="(\d+)"[^>]*>([^<]+)</option>', alice.get("/me").text)
    labels = {int(v): text for v, text in options}
    assert labels[old_phase].startswith(f"{OLD_TITLE}")
    assert labels[new_phase].startswith("Edition twelve · CHEM · validation (")

    by_form = {
        "alice-new": _form_upload(alice, new_phase, _constant(edition, "0.5")),
        "bob-old": _form_upload(bob, old_phase, AJOO.read_bytes()),
        "cara-new": _form_upload(cara, new_phase, _constant(edition, "0.25")),
    }
    by_api = {
        "alice-old": _api_upload(two, "alice", old_phase, AJOO.read_bytes()),
        "bob-new": _api_upload(two, "bob", new_phase, _constant(edition, "0.3")),
    }
    assert two.run_queue() == 5
    chem = load_bundle(edition).chem
    with two.ctx.db.read() as session:
        scores = {}
        for key, sid in {**by_form, **by_api}.items():
            submission = session.get(Submission, sid)
            assert submission is not None
            expected_phase = new_phase if key.endswith("-new") else old_phase
            assert submission.phase_id == expected_phase, key
            (evaluation,) = submission.evaluations
            assert evaluation.verdict == "scored", (key, evaluation.message)
            scores[key] = evaluation.score
    assert scores["bob-old"] == scores["alice-old"] == AJOO_VALIDATION_PINNED
    for key, value in (("alice-new", 0.5), ("cara-new", 0.25), ("bob-new", 0.3)):
        n = len(chem.instances)
        expected = score_controls(chem, np.full((n, chem.control_dim), value), "validation")
        assert scores[key] == expected.score, key

    # the two boards are separate: each links only its own competition's submissions
    old_board = valid_page(two.client().get("/c/lbd2021/tracks/chem/phases/validation"))
    new_board = valid_page(two.client().get(f"/c/{NEW}/tracks/chem/phases/validation"))
    assert _board_links(old_board) == {by_form["bob-old"], by_api["alice-old"]}
    assert _board_links(new_board) == {by_form["alice-new"], by_form["cara-new"], by_api["bob-new"]}
    assert "cara&#39;s crew" not in old_board
    assert "cara&#39;s crew" in new_board
    assert "<h1>CHEM · validation</h1>" in new_board
    assert f'data-live-url="/c/{NEW}/tracks/chem/phases/validation/status.json"' in new_board
    status = two.client().get(f"/c/{NEW}/tracks/chem/phases/validation/status.json")
    assert status.json()["active"] == 0

    # /me names the competition of each submission; a submission's page links back to its own
    me = valid_page(alice.get("/me"))
    mine = re.search(r'<table id="mine".*?</table>', me, re.S)
    assert mine is not None
    assert "Edition twelve · CHEM · validation" in mine.group(0)
    assert f"{OLD_TITLE}" in mine.group(0)
    page = valid_page(alice.get(f"/submissions/{by_form['alice-new']}"))
    meta = re.search(r'<p class="meta" id="submission-meta">(.*?)</p>', page, re.S)
    assert meta is not None
    assert f'<a href="/c/{NEW}/">Edition twelve</a>' in meta.group(1)
    assert f'href="/c/{NEW}/tracks/chem/phases/validation"' in meta.group(1)


def test_the_urls_of_one_competition_per_server_still_reach_lbd2021(two: Site) -> None:
    anon = two.client()
    for old, new in (
        ("/tracks/chem/phases/validation", "/c/lbd2021/tracks/chem/phases/validation"),
        ("/tracks/robo/phases/final?q=a+b", "/c/lbd2021/tracks/robo/phases/final?q=a+b"),
        (
            "/tracks/chem/phases/final/status.json",
            "/c/lbd2021/tracks/chem/phases/final/status.json",
        ),
        (
            "/organizer/tracks/chem/phases/final/result-sets",
            "/c/lbd2021/organizer/tracks/chem/phases/final/result-sets",
        ),
        (
            "/organizer/tracks/chem/phases/final/result-sets/publish",
            "/c/lbd2021/organizer/tracks/chem/phases/final/result-sets/publish",
        ),
    ):
        moved = anon.get(old)
        assert (moved.status_code, moved.headers["location"]) == (308, new), old
    board = valid_page(anon.get("/c/lbd2021/tracks/chem/phases/validation"))
    assert f"{OLD_TITLE}" in board.split("<main", 1)[0]
    # a form posted to an old organizer address is repeated at the new one (308 keeps the POST)
    olga = two.client("olga")
    sets = olga.get("/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets").text
    posted = olga.post(
        "/organizer/tracks/chem/phases/validation/result-sets/rerun", data={"csrf": csrf_of(sets)}
    )
    assert posted.status_code == 308
    target = posted.headers["location"]
    assert target == "/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets/rerun"
    done = olga.post(target, data={"csrf": csrf_of(sets)})
    assert done.status_code == 303
    assert (
        done.headers["location"] == "/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets"
    )
    # an upload script of those days (POST by names) lands in lbd2021
    alice = two.client("alice")
    legacy = alice.post(
        "/me/tracks/chem/phases/validation/submissions",
        data={"csrf": csrf_of(alice.get("/me").text)},
        files={"file": ("s.csv", AJOO.read_bytes(), "text/csv")},
    )
    assert legacy.status_code == 303, legacy.text
    with two.ctx.db.read() as session:
        got = session.get(Submission, int(legacy.headers["location"].rsplit("/", 1)[1]))
        assert got is not None
        assert got.phase_id == _ids(two)["lbd2021", "chem", "validation"]


def test_unknown_competitions_get_not_found_pages(two: Site) -> None:
    browser = two.client()
    html = {"Accept": "text/html"}
    for path in ("/c/nope/", "/c/nope/tracks/chem/phases/validation", "/c/nope/organizer"):
        page = browser.get(path, headers=html)
        signed_out = path == "/c/nope/organizer"  # sent to sign in first, as every organizer page
        assert page.status_code == (303 if signed_out else 404), path
    assert "There is no competition nope here." in valid_page(browser.get("/c/nope/"))
    olga = two.client("olga")
    assert olga.get("/c/nope/organizer").status_code == 404
    assert olga.get("/c/nope/organizer/tracks/chem/phases/final/result-sets").status_code == 404
    status = browser.get("/c/nope/tracks/chem/phases/validation/status.json")
    assert (status.status_code, status.json()) == (404, {"detail": "no such phase"})
    # a track or phase the competition does not have
    assert browser.get(f"/c/{NEW}/tracks/chem/phases/nope").status_code == 404


def test_organizer_pages_per_competition(two: Site, edition: Path) -> None:
    ids = _ids(two)
    alice = two.client("alice")
    waiting_new = _form_upload(alice, ids[NEW, "chem", "validation"], _constant(edition, "0.5"))
    waiting_old = _form_upload(alice, ids["lbd2021", "chem", "validation"], AJOO.read_bytes())
    olga = two.client("olga")
    everything = valid_page(olga.get("/organizer"))
    phases = re.search(r'<div id="phases">(.*?)</div>', everything, re.S)
    assert phases is not None
    assert re.findall(r'<h3 class="competition-heading"><a href="([^"]+)">', phases.group(1)) == [
        "/c/lbd2021/organizer",
        f"/c/{NEW}/organizer",
    ]
    assert f'href="/c/{NEW}/organizer/tracks/robo/phases/final/result-sets"' in phases.group(1)
    waiting = re.search(r'<table id="waiting".*?</table>', everything, re.S)
    assert waiting is not None
    rows = re.findall(r'<a href="/submissions/(\d+)">.*?<td>([^<]*)</td>', waiting.group(0))
    assert {int(sid): where for sid, where in rows} == {
        waiting_new: "Edition twelve · CHEM · validation",
        waiting_old: "Learning by Doing 2021 · CHEM · validation",
    }

    own = valid_page(olga.get(f"/c/{NEW}/organizer"))
    assert "<h1>Organizer · Edition twelve</h1>" in own
    assert f'href="/submissions/{waiting_new}"' in own
    assert f'href="/submissions/{waiting_old}"' not in own  # another competition's evaluation
    assert "/c/lbd2021/organizer/tracks/" not in own
    sets = valid_page(olga.get(f"/c/{NEW}/organizer/tracks/chem/phases/validation/result-sets"))
    assert f'action="/c/{NEW}/organizer/tracks/chem/phases/validation/result-sets/rerun"' in sets
    assert f'href="/c/{NEW}/organizer"' in sets
    # a failed evaluation of lbd2021 shows on its page and the server's, not on the edition's
    assert two.run_queue() == 2
    with two.ctx.db.write() as session:
        evaluation = session.scalars(
            select(Evaluation).where(Evaluation.submission_id == waiting_old)
        ).one()
        evaluation.verdict, evaluation.message = "runtime_error", "recorded as failed by the test"
    for path, shown in (
        ("/organizer", True),
        ("/c/lbd2021/organizer", True),
        (f"/c/{NEW}/organizer", False),
    ):
        page = valid_page(olga.get(path))
        counts = re.search(r'<table id="failure-counts">.*?</table>', page, re.S)
        assert (counts is not None and "runtime_error" in counts.group(0)) is shown, path
        assert (f'href="/submissions/{waiting_old}"' in page) is shown, path
    # participants are turned away from both
    assert alice.get(f"/c/{NEW}/organizer").status_code == 403


def test_each_overview_tells_the_command_line_client_its_competition(two: Site) -> None:
    """With two competitions the ``lbd`` client must be told which (LBD_COMPETITION); each
    overview's example names its own, and its HTTP examples its own phases' ids."""
    ids = _ids(two)
    for slug in ("lbd2021", NEW):
        page = valid_page(two.client().get(f"/c/{slug}/"))
        assert f"export LBD_COMPETITION={slug}\n" in page
        assert f"/api/v1/phases/{ids[slug, 'chem', 'validation']}/submissions" in page
        other = NEW if slug == "lbd2021" else "lbd2021"
        assert f"/api/v1/phases/{ids[other, 'chem', 'validation']}/submissions" not in page
