"""Every page as its users see it, in Debian's Chromium at 390 px (a phone) and 1400 px (a laptop):
no page scrolls sideways; on the board every ranked row's score is in view beside a 70-character
team name; and the actions people do most (sign in, upload, rerun, publish with its confirmation)
work with the keyboard alone.

One `lbd serve` (SQLite, one embedded worker, the real CHEM and ROBO evaluators, ROBO on the local
runner with our own controllers) holds CHEM and ROBO results of four teams, a team whose only
submission failed, and a hidden final phase, and beside lbd2021 a generated edition (added by the
organizer through the API) with a CHEM result: so ``/`` is the list of competitions. Screenshots
go to ``test-artifacts/screenshots/``.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
import pytest
from _repo_on_path import REPO
from browser_support import (
    Server,
    chromium,
    form_upload,
    images_loaded,
    page_overflow,
    serve,
    shot,
    sign_in,
    signed_in_http,
    tab_to,
    wait_done,
)
from conftest import AJOO
from playwright.sync_api import Browser, Page

from simulators.bundle import default_bundle_path, load_bundle
from simulators.chem.scoring import score_controls
from simulators.editions.generate import EditionOptions, new_edition

pytestmark = [pytest.mark.browser, pytest.mark.slow]

EDITION = EditionOptions(
    seed=12, chem_systems=2, robots=3, chem_instances=4, chem_training=1, robo_training=1,
    title="Edition twelve of the Learning-by-Doing control problems",
)  # fmt: skip
EDITION_SLUG = "edition-12"
LONG_TEAM = "The Extraordinarily Long-Named Collective of Reaction Network Controllers"
CORPUS = REPO / "tests" / "corpus" / "robo"
WIDTHS = (390, 1400)


@dataclass
class Competition:
    server: Server
    long_token: str
    chem_sid: int
    robo_sid: int
    failed_sid: int
    edition_sid: int
    edition: Path


def scaled(factor: float) -> bytes:
    """Ajoo's file with every control scaled: worse, still sensible."""
    lines = AJOO.read_text().splitlines()
    header = lines[0].split(",")
    u = [i for i, name in enumerate(header) if re.fullmatch(r"U\d", name)]
    out = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        out.append(
            ",".join(repr(float(c) * factor) if i in u and c else c for i, c in enumerate(cells))
        )
    return ("\n".join(out) + "\n").encode()


def zeroed(template: bytes) -> bytes:
    """A submission template with every control 0 (a valid, poor CHEM upload)."""
    lines = template.decode().splitlines()
    header = lines[0].split(",")
    u = [i for i, name in enumerate(header) if re.fullmatch(r"U\d", name)]
    rows = [
        ",".join("0" if i in u else c for i, c in enumerate(line.split(","))) for line in lines[1:]
    ]
    return ("\n".join([lines[0], *rows]) + "\n").encode()


@pytest.fixture(scope="module")
def competition(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Competition]:
    assert len(LONG_TEAM) >= 70  # the acceptance asks for a 70-character name
    with serve(tmp_path_factory.mktemp("lbd-layout")) as server:
        long_token = server.create_user("lea", LONG_TEAM)
        teams = {
            "lea": signed_in_http(server, long_token),
            "bo": signed_in_http(server, server.create_user("bo", "bobcats")),
            "cy": signed_in_http(server, server.create_user("cy", "cyclists")),
            "di": signed_in_http(server, server.create_user("di", "dynamo")),
        }
        zero = (CORPUS / "zero_bare" / "controller.py").read_bytes()
        crash = (CORPUS / "crash_in_get_input" / "controller.py").read_bytes()
        sids = [
            ("lea", chem := form_upload(teams["lea"], "chem", "validation", AJOO.read_bytes(), "ajoo.csv")),
            ("bo", form_upload(teams["bo"], "chem", "validation", scaled(0.5), "half.csv")),
            ("cy", form_upload(teams["cy"], "chem", "validation", scaled(0.1), "tenth.csv")),
            ("lea", form_upload(teams["lea"], "chem", "final", AJOO.read_bytes(), "ajoo.csv")),
            ("lea", robo := form_upload(teams["lea"], "robo", "validation", zero, "controller.py")),
            ("di", failed := form_upload(teams["di"], "robo", "validation", crash, "controller.py")),
        ]  # fmt: skip
        root = tmp_path_factory.mktemp("edition") / "e"
        edition = new_edition(root, load_bundle(default_bundle_path()), EDITION).root
        added = httpx.post(
            f"{server.url}/api/v1/competitions",
            json={"bundle": str(edition)},
            headers={"Authorization": f"Bearer {server.organizer_token}"},
            timeout=120,
        )
        assert added.status_code == 201, added.text
        new_ids = {
            (t["name"], p["name"]): p["id"] for t in added.json()["tracks"] for p in t["phases"]
        }
        template = (edition / "chem" / "starter_kit" / "submission_template.csv").read_bytes()
        upload = zeroed(template)
        ed_sid = form_upload(teams["bo"], "chem", new_ids["chem", "validation"], upload, "z.csv")
        sids.append(("bo", ed_sid))
        for who, sid in sids:
            wait_done(teams[who], sid, timeout=600)
        yield Competition(server, long_token, chem, robo, failed, ed_sid, edition)
        for client in teams.values():
            client.close()


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with chromium() as instance:
        yield instance


def new_page(browser: Browser, width: int, server: Server, token: str | None = None) -> Page:
    context = browser.new_context(viewport={"width": width, "height": 900}, is_mobile=width < 600)
    page = context.new_page()
    if token is not None:
        sign_in(page, server, token)
    return page


def pages_of(c: Competition) -> dict[str, tuple[str, str]]:
    """name -> (who, path): every page of the site."""
    return {
        "competitions": ("anyone", "/"),
        "overview": ("anyone", "/c/lbd2021/"),
        "overview-edition": ("participant", f"/c/{EDITION_SLUG}/"),
        "board-edition": ("participant", f"/c/{EDITION_SLUG}/tracks/chem/phases/validation"),
        "submission-edition": ("organizer", f"/submissions/{c.edition_sid}"),
        "organizer-competition": ("organizer", f"/c/{EDITION_SLUG}/organizer"),
        "board-chem": ("participant", "/c/lbd2021/tracks/chem/phases/validation"),
        "board-robo": ("participant", "/c/lbd2021/tracks/robo/phases/validation"),
        "board-final-hidden": ("participant", "/c/lbd2021/tracks/chem/phases/final"),
        "board-search": ("anyone", "/c/lbd2021/tracks/chem/phases/validation?q=collective"),
        "submission-chem": ("participant", f"/submissions/{c.chem_sid}"),
        "submission-robo": ("participant", f"/submissions/{c.robo_sid}"),
        "submission-robo-failed": ("organizer", f"/submissions/{c.failed_sid}"),
        "me": ("participant", "/me"),
        "sign-in": ("anyone", "/sign-in"),
        "not-found": ("anyone", "/no/such/page"),
        "organizer": ("organizer", "/organizer"),
        "result-sets": ("organizer", "/c/lbd2021/organizer/tracks/chem/phases/final/result-sets"),
        "publish-confirmation": (
            "organizer",
            "/c/lbd2021/organizer/tracks/chem/phases/final/result-sets/publish",
        ),
    }


@pytest.mark.parametrize("width", WIDTHS)
def test_no_page_scrolls_sideways(competition: Competition, browser: Browser, width: int) -> None:
    server = competition.server
    tokens = {
        "anyone": None,
        "participant": competition.long_token,
        "organizer": server.organizer_token,
    }
    viewers = {who: new_page(browser, width, server, token) for who, token in tokens.items()}
    errors: list[str] = []
    for page in viewers.values():
        page.on("pageerror", lambda exc: errors.append(str(exc)))
    too_wide = {}
    for name, (who, path) in pages_of(competition).items():
        page = viewers[who]
        response = page.goto(f"{server.url}{path}")
        assert response is not None
        assert response.status == (404 if name == "not-found" else 200), name
        images_loaded(page)
        if page_overflow(page) > 0:
            too_wide[name] = page_overflow(page)
        shot(page, f"{name}-{width}")
    assert too_wide == {}, f"pages wider than {width} px: {too_wide}"
    assert errors == []


@pytest.mark.parametrize("width", WIDTHS)
def test_every_ranked_score_is_in_view_beside_a_long_team_name(
    competition: Competition, browser: Browser, width: int
) -> None:
    page = new_page(browser, width, competition.server, competition.long_token)
    page.goto(f"{competition.server.url}/c/lbd2021/tracks/chem/phases/validation")
    region = page.locator("#board-region .scroll")
    view = region.bounding_box()
    assert view is not None

    def ranked_scores_in_view() -> list[str]:
        """The team of every ranked row whose score cell is outside the board's visible region."""
        out: list[str] = page.evaluate(
            """view => [...document.querySelectorAll('#board tbody tr')].filter(tr =>
                !tr.classList.contains('unranked')).filter(tr => {
                const r = tr.cells[2].getBoundingClientRect();
                return r.left < view.x - 0.5 || r.right > view.x + view.width + 0.5
                    || r.right > window.innerWidth || r.width < 20;
              }).map(tr => tr.cells[1].textContent.trim())""",
            view,
        )
        return out

    rows = page.locator("#board tbody tr:not(.unranked)").count()
    assert rows == 3
    assert ranked_scores_in_view() == []
    # the per-system columns scroll inside the board's own region; rank, team and score stay
    region.evaluate("r => { r.scrollLeft = r.scrollWidth; }")
    page.wait_for_timeout(100)
    assert ranked_scores_in_view() == []
    # the long name is cut on screen, whole in the link and its tooltip, and its row is the
    # viewer's own, marked
    link = page.locator("#board tbody a", has_text=LONG_TEAM)
    assert link.get_attribute("title") == LONG_TEAM
    assert link.inner_text() == LONG_TEAM
    assert link.evaluate("a => a.scrollWidth > a.clientWidth")  # ellipsis
    assert page.locator("#my-team").count() == 1
    assert LONG_TEAM in page.locator("#my-team").inner_text()
    assert (
        page.locator("#my-rank").inner_text().startswith(f"Your team {LONG_TEAM} is ranked 1 of 3.")
    )
    assert page_overflow(page) == 0
    shot(page, f"board-long-name-{width}")


def test_the_robo_board_lists_a_team_whose_only_submission_failed_last_without_a_rank(
    competition: Competition, browser: Browser
) -> None:
    page = new_page(browser, 1400, competition.server)
    page.goto(f"{competition.server.url}/c/lbd2021/tracks/robo/phases/validation")
    rows = page.eval_on_selector_all(
        "#board tbody tr",
        "rows => rows.map(r => [r.className, r.cells[0].textContent, r.cells[1].textContent])",
    )
    assert rows == [["", "1", LONG_TEAM], ["unranked", "—", "dynamo"]]
    assert "1 team has no scored submission yet" in page.locator("#unranked-note").inner_text()


def test_keyboard_only_sign_in_and_upload(competition: Competition, browser: Browser) -> None:
    server = competition.server
    token = server.create_user("kay", "keyboarders")
    page = new_page(browser, 1400, server)
    # Playwright turns on file-chooser interception with a message it does not wait for; a
    # listener from the start makes sure it is on long before the key press (else a loaded
    # machine can see the native chooser open unobserved, and the wait below times out)
    page.on("filechooser", lambda _chooser: None)
    page.goto(f"{server.url}/sign-in")
    tab_to(page, "#token")
    page.keyboard.type(token)
    page.keyboard.press("Enter")
    page.wait_for_url(f"{server.url}/me")
    assert "keyboarders" in page.locator("h1").inner_text()
    # the upload form: the phase picked with the arrow keys, the file chosen from the keyboard
    tab_to(page, "#upload-phase")
    picked = page.locator("#upload-phase option:checked")
    assert "Learning by Doing 2021 · CHEM · validation (" in picked.inner_text()
    page.keyboard.press("ArrowDown")  # CHEM · final
    assert "Learning by Doing 2021 · CHEM · final (" in picked.inner_text()
    tab_to(page, "#upload-file")
    with page.expect_file_chooser() as chooser:
        page.keyboard.press("Space")
    chooser.value.set_files(str(AJOO))
    tab_to(page, "#upload-form button[type=submit]")
    page.keyboard.press("Enter")
    page.wait_for_url(re.compile(r".*/submissions/\d+$"))
    meta = page.locator("#submission-meta").inner_text()
    assert "CHEM · final" in meta
    assert re.search(r"UTC · file submission\.csv\s*$", meta)  # spaced, not "UTC· file"


def test_keyboard_only_rerun_and_publish_with_its_confirmation(
    competition: Competition, browser: Browser
) -> None:
    server = competition.server
    page = new_page(browser, 1400, server)
    page.goto(f"{server.url}/sign-in")
    tab_to(page, "#token")
    page.keyboard.type(server.organizer_token)
    page.keyboard.press("Enter")
    page.wait_for_url(f"{server.url}/me")
    page.goto(f"{server.url}/c/lbd2021/organizer/tracks/chem/phases/final/result-sets")
    # rerun the phase
    tab_to(page, "#rerun-phase")
    page.keyboard.press("Enter")
    page.wait_for_selector("#flash")
    flash = page.locator("#flash")
    assert flash.get_attribute("class") == "notice"
    assert re.match(r"Result set \d+ created with \d+ evaluations? queued", flash.inner_text())
    # publish: the button leads to the confirmation, which says it cannot be undone
    tab_to(page, "#publish-link")
    page.keyboard.press("Enter")
    page.wait_for_url(re.compile(r".*/result-sets/publish$"))
    assert "This cannot be undone." in page.locator("#publish-warning").inner_text()
    assert (
        "Scores are hidden"
        in signed_in_http(server, competition.long_token)
        .get("/c/lbd2021/tracks/chem/phases/final")
        .text
    )  # nothing published yet
    tab_to(page, "#publish-form button[type=submit]")
    page.keyboard.press("Enter")
    page.wait_for_selector("#flash")
    assert page.locator("#flash").inner_text().startswith("Published:")
    board = (
        signed_in_http(server, competition.long_token)
        .get("/c/lbd2021/tracks/chem/phases/final")
        .text
    )
    assert ">0.0890<" in board  # ACCEPTANCE.md: Ajoo's final score, now public


def test_lbd_serve_lists_both_competitions_and_scores_each_upload_by_its_own_bundle(
    competition: Competition,
) -> None:
    """The acceptance of issue 14 item 3 on a real ``lbd serve``: lbd2021 and the edition listed
    by the API and on ``/``; the edition's upload (all zeros, through the page form) scored
    against the edition's own instances; its board holds only its own submission."""
    server = competition.server
    organizer = {"Authorization": f"Bearer {server.organizer_token}"}
    listed = httpx.get(f"{server.url}/api/v1/competitions", timeout=60).json()
    assert [c["slug"] for c in listed] == ["lbd2021", EDITION_SLUG]
    front = httpx.get(f"{server.url}/", timeout=60).text
    assert 'id="competition-lbd2021"' in front
    assert f'id="competition-{EDITION_SLUG}"' in front
    got = httpx.get(
        f"{server.url}/api/v1/submissions/{competition.edition_sid}", headers=organizer, timeout=60
    ).json()
    chem = load_bundle(competition.edition).chem
    zero = score_controls(chem, np.zeros((len(chem.instances), chem.control_dim)), "validation")
    assert got["score"] == zero.score
    assert got["provenance"]["bundle_checksum"] == load_bundle(competition.edition).checksum
    board = httpx.get(f"{server.url}/c/{EDITION_SLUG}/tracks/chem/phases/validation", timeout=60)
    links = set(re.findall(r'href="/submissions/(\d+)"', board.text.split("<main", 1)[1]))
    assert links == {str(competition.edition_sid)}
    old = httpx.get(f"{server.url}/c/lbd2021/tracks/chem/phases/validation", timeout=60).text
    assert f'href="/submissions/{competition.edition_sid}"' not in old
    assert f'href="/submissions/{competition.chem_sid}"' in old
