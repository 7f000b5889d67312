"""The pages in a real browser: Debian's Chromium driven by Playwright against `lbd serve` in a
subprocess (SQLite, one embedded worker, the real CHEM evaluator).

Covers: load the leaderboard, sort, search (no reload), open a submission and watch its progress
advance to done, see the plots render (non-empty images, the right count), upload a bad file and
see the API's error, a hidden final phase shows no scores to a participant, pages without
JavaScript. Screenshots of every page go to ``test-artifacts/screenshots/``.
"""

from __future__ import annotations

import csv
import io
import re
import time
from collections.abc import Iterator

import httpx
import pytest
from browser_support import (
    Server,
    chromium,
    form_upload,
    serve,
    shot,
    sign_in,
    signed_in_http,
    wait_done,
)
from conftest import AJOO
from playwright.sync_api import Browser, FilePayload, Page
from playwright.sync_api import Error as PlaywrightError

pytestmark = [pytest.mark.browser, pytest.mark.slow]

BAD_CSV = b"ID,System,U1\n1!,system_01,0.5\n"
ZERO_CONTROLLER = (
    b"class controller:\n"
    b"    def __init__(self, system, d_control):\n"
    b"        self.p = d_control\n"
    b"    def get_input(self, state, position, target):\n"
    b"        return [0.0] * self.p\n"
)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with serve(tmp_path_factory.mktemp("lbd-serve")) as running:
        yield running


def zero_controls() -> bytes:
    """Ajoo's file with every control set to 0.0 (ACCEPTANCE.md: validation 0.945252)."""
    rows = list(csv.reader(io.StringIO(AJOO.read_text())))
    header = rows[0]
    columns = [i for i, name in enumerate(header) if re.fullmatch(r"U\d", name)]
    for row in rows[1:]:
        for i in columns:
            if i < len(row) and row[i] != "":
                row[i] = "0.0"
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerows(rows)
    return out.getvalue().encode()


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with chromium() as instance:
        yield instance


def upload_in_page(page: Page, track: str, phase: str, name: str, data: bytes) -> None:
    """The /me upload form: pick the track and phase (options are phase ids, labelled with the
    names), choose the file, upload."""
    option = page.locator("#upload-phase option", has_text=f"{track.upper()} · {phase} (")
    page.locator("#upload-phase").select_option(option.get_attribute("value"))
    mime = "text/csv" if name.endswith(".csv") else "application/octet-stream"
    page.locator("#upload-file").set_input_files(
        files=FilePayload(name=name, mimeType=mime, buffer=data)
    )
    page.locator("#upload-form").get_by_role("button", name="Upload").click()


def uploads_left(page: Page, track: str, phase: str) -> str:
    return page.locator(
        "#upload-phase option", has_text=f"{track.upper()} · {phase} ("
    ).inner_text()


def test_pages_in_a_real_browser(server: Server, browser: Browser) -> None:
    alice_token = server.create_user("alice", "Alice's <team>")
    bob = signed_in_http(server, server.create_user("bob", "bobcats"))
    carol = signed_in_http(server, server.create_user("carol", "carolina"))

    # two teams submit first, so alice's submission waits in the queue behind them
    bob_sid = form_upload(bob, "chem", "validation", zero_controls(), "zero.csv")
    carol_sid = form_upload(carol, "chem", "validation", AJOO.read_bytes(), "ajoo.csv")

    context = browser.new_context(viewport={"width": 1280, "height": 900})
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(f"{server.url}/sign-in")
    shot(page, "sign-in")
    sign_in(page, server, alice_token)

    # --- upload through the form, then watch the progress on the submission page
    upload_in_page(page, "chem", "validation", "ajoo.csv", AJOO.read_bytes())
    page.wait_for_url(re.compile(r".*/submissions/\d+$"))
    alice_sid = int(page.url.rsplit("/", 1)[1])
    shot(page, "submission-waiting")
    seen: list[str] = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if page.locator("#verdict").count():
            break
        label = page.locator("#progress-text")
        try:
            if label.count():
                text = label.inner_text(timeout=2000)
                if not seen or seen[-1] != text:
                    seen.append(text)
                value = page.eval_on_selector("#progress-bar", "b => [b.value, b.max]")
                assert 0 <= value[0] <= value[1]
        except PlaywrightError:  # the page reloaded with the verdict while we read it
            pass
        time.sleep(0.1)
    else:
        pytest.fail(f"the page never showed a verdict; progress seen: {seen}")
    assert seen, "no progress was ever shown"
    for label_text in seen:  # queued behind bob and carol, then running, then done
        assert re.fullmatch(r"queued \(position \d\)|running|\d+/300 instances", label_text), seen
    assert page.locator("#verdict").inner_text() == "scored"
    assert page.locator("#score").inner_text() == "0.0841"  # ACCEPTANCE.md, validation 0.084143

    # --- plots: the distribution, the controls and the worst instance of each of the 6 systems,
    # drawn by the worker at twice their page size
    page.evaluate(
        "document.querySelectorAll('img[loading=lazy]').forEach(i => i.loading = 'eager')"
    )
    page.wait_for_function(
        "() => [...document.querySelectorAll('img.plot')].every(i => i.complete && i.naturalWidth > 0)",
        timeout=60_000,
    )
    sizes = page.eval_on_selector_all(
        "img.plot",
        "imgs => imgs.map(i => [i.naturalWidth, i.naturalHeight,"
        " +i.getAttribute('width'), +i.getAttribute('height')])",
    )
    assert len(sizes) == 8
    assert all(w == 2 * cw and h == 2 * ch and cw > 500 for w, h, cw, ch in sizes), sizes
    shot(page, "submission-done")

    wait_done(bob, bob_sid)
    wait_done(carol, carol_sid)

    # --- the leaderboard: rank order, sort by clicking headers, search without a reload
    page.goto(f"{server.url}/c/lbd2021/tracks/chem/phases/validation")
    shot(page, "leaderboard")

    def teams() -> list[str]:
        names: list[str] = page.eval_on_selector_all(
            "#board tbody tr:not([hidden]) th", "cells => cells.map(c => c.textContent.trim())"
        )
        return names

    # carol and alice submitted the same file: they share rank 1, the earlier submission first
    assert teams() == ["carolina", "Alice's <team>", "bobcats"]
    ranks = page.eval_on_selector_all(
        "#board tbody tr td:first-child", "c => c.map(x => x.textContent)"
    )
    assert ranks == ["1", "1", "3"]
    page.evaluate("window.__noReload = 42")
    page.get_by_role("button", name="Score").click()  # ascending: the rank order
    assert teams() == ["carolina", "Alice's <team>", "bobcats"]
    page.get_by_role("button", name="Score").click()  # descending; ties keep their order
    assert teams() == ["bobcats", "carolina", "Alice's <team>"]
    assert page.get_attribute("#board thead th:nth-child(3)", "aria-sort") == "descending"
    page.get_by_role("button", name="Team").click()
    assert teams() == ["Alice's <team>", "bobcats", "carolina"]
    page.get_by_label("Search teams").fill("CAT")
    assert teams() == ["bobcats"]
    assert page.locator("#board-count").inner_text() == "1 of 3 teams"
    page.get_by_label("Search teams").press("Enter")  # filters in place, keeps ?q= in the URL
    assert page.evaluate("window.__noReload") == 42
    assert page.url.endswith("?q=CAT")
    shot(page, "leaderboard-search")
    page.get_by_label("Search teams").fill("")
    assert len(teams()) == 3
    assert page.url.endswith("/c/lbd2021/tracks/chem/phases/validation")
    # a shared link with ?q= holds the server's matches only; widening the search fetches the
    # whole board in place (no reload) and filters it from then on
    page.goto(f"{server.url}/c/lbd2021/tracks/chem/phases/validation?q=CAT")
    assert teams() == ["bobcats"]
    page.evaluate("window.__noReload = 41")
    page.get_by_label("Search teams").fill("ca")
    page.wait_for_function("() => document.querySelectorAll('#board tbody tr').length === 3")
    assert teams() == ["carolina", "bobcats"]
    assert page.locator("#board-count").inner_text() == "2 of 3 teams"
    page.get_by_label("Search teams").fill("")
    assert len(teams()) == 3
    assert page.evaluate("window.__noReload") == 41

    # --- the board refreshes itself while an evaluation runs
    second = signed_in_http(server, server.create_user("dave", "dave's"))
    dave_sid = form_upload(second, "chem", "validation", AJOO.read_bytes(), "ajoo.csv")
    page.goto(f"{server.url}/c/lbd2021/tracks/chem/phases/validation")
    page.evaluate("window.__noReload = 43")
    page.wait_for_function(
        "() => document.querySelectorAll('#board tbody tr').length === 4", timeout=60_000
    )
    assert page.evaluate("window.__noReload") == 43
    wait_done(second, dave_sid)

    # --- a bad upload shows the API's problem and costs nothing
    page.goto(f"{server.url}/me")
    before = uploads_left(page, "chem", "validation")
    upload_in_page(page, "chem", "validation", "bad.csv", BAD_CSV)
    page.wait_for_selector("#upload-problem")
    problem = page.locator("#upload-problem").inner_text()
    api = httpx.post(
        f"{server.url}/api/v1/phases/1/submissions",
        headers={"Authorization": f"Bearer {alice_token}"},
        files={"file": ("bad.csv", BAD_CSV, "text/csv")},
    ).json()
    assert api["code"] in problem
    assert api["detail"] in problem
    assert "cost no quota" in problem
    assert "Unprocessable" not in problem
    assert uploads_left(page, "chem", "validation") == before
    shot(page, "me-bad-upload")

    # --- a hidden final phase shows no scores to a participant
    final_sid = form_upload(
        signed_in_http(server, alice_token), "chem", "final", AJOO.read_bytes(), "ajoo.csv"
    )
    wait_done(signed_in_http(server, alice_token), final_sid)
    page.goto(f"{server.url}/c/lbd2021/tracks/chem/phases/final")
    assert "Scores are hidden" in page.inner_text("main")
    assert not re.search(r"\d\.\d{3}", page.inner_text("main"))
    assert page.locator("#board").count() == 0
    shot(page, "leaderboard-final-hidden")
    page.goto(f"{server.url}/submissions/{final_sid}")
    assert page.locator("#score").inner_text() == "hidden"
    assert not re.search(r"\d\.\d{3}", page.inner_text("main"))
    assert page.locator("img.plot").count() == 0
    shot(page, "submission-final-hidden")
    page.goto(f"{server.url}/me")
    shot(page, "me")

    # --- the organizer sees queue, workers and the hidden scores, and can publish
    organizer = browser.new_context(viewport={"width": 1280, "height": 900}).new_page()
    sign_in(organizer, server, server.organizer_token)
    organizer.goto(f"{server.url}/organizer")
    assert organizer.locator("#queue-depth").inner_text() == "0"
    assert "yes" in organizer.locator("#workers").inner_text()
    shot(organizer, "organizer")
    organizer.goto(f"{server.url}/c/lbd2021/organizer/tracks/chem/phases/final/result-sets")
    shot(organizer, "result-sets")
    organizer.get_by_role("link", name="Publish the official scores…").click()
    organizer.wait_for_selector("text=This cannot be undone.")
    shot(organizer, "publish-confirmation")
    organizer.get_by_role("button", name="Yes, publish the official scores").click()
    organizer.wait_for_selector("#flash >> text=Published")
    page.goto(f"{server.url}/c/lbd2021/tracks/chem/phases/final")
    assert page.locator("#board tbody tr").count() == 1
    assert "0.0890" in page.inner_text("#board")  # ACCEPTANCE.md: Ajoo final 0.08900573360205216

    # --- readable on a phone
    phone = browser.new_context(viewport={"width": 390, "height": 844}, is_mobile=True).new_page()
    phone.goto(f"{server.url}/c/lbd2021/tracks/chem/phases/validation")
    width = phone.evaluate("document.documentElement.scrollWidth")
    assert width <= 390 + 1, "the page scrolls sideways on a phone (only the table may)"
    shot(phone, "leaderboard-phone")
    phone.goto(f"{server.url}/submissions/{alice_sid}")
    assert phone.evaluate("document.documentElement.scrollWidth") <= 391
    shot(phone, "submission-phone")

    assert errors == [], errors


def test_pages_work_without_javascript(server: Server, browser: Browser) -> None:
    context = browser.new_context(java_script_enabled=False)
    page = context.new_page()
    page.goto(f"{server.url}/c/lbd2021/tracks/chem/phases/validation")
    rows = page.locator("#board tbody tr").count()
    assert rows >= 1
    assert page.locator("#board thead button").count() == 0  # sorting is the script's addition
    page.get_by_label("Search teams").fill("zzz-nobody")
    page.get_by_role("button", name="Search").click()
    page.wait_for_url(re.compile(r".*\?q=zzz-nobody$"))
    assert "No team matches" in page.inner_text("main")
    page.goto(f"{server.url}/sign-in")
    assert page.get_by_label("API token").count() == 1
    shot(page, "leaderboard-no-js")


def test_robo_progress_advances_and_plots_render(server: Server, browser: Browser) -> None:
    """A real ROBO evaluation (the zero controller, 240 validation trajectories, local runner):
    the progress bar advances trajectory by trajectory to done, then the plots render."""
    token = server.create_user("rob", "roboteers")
    page = browser.new_context(viewport={"width": 1280, "height": 900}).new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    sign_in(page, server, token)
    upload_in_page(page, "robo", "validation", "controller.py", ZERO_CONTROLLER)
    page.wait_for_url(re.compile(r".*/submissions/\d+$"))
    done: list[int] = []
    deadline = time.monotonic() + 300
    read_bar = """() => {
        if (document.querySelector('#verdict')) return 'done';
        const b = document.querySelector('#progress-bar');
        return b ? [b.value, b.max] : null;
    }"""
    while time.monotonic() < deadline:
        try:
            bar = page.evaluate(read_bar)
        except PlaywrightError:  # the live update replaced the page while we read it
            bar = None
        if bar == "done":
            break
        if bar is not None:
            value, maximum = bar
            if maximum == 240 and (not done or value != done[-1]):
                done.append(int(value))
                if len(done) == 3:
                    shot(page, "submission-robo-running")
        time.sleep(0.2)
    page.wait_for_selector("#verdict")
    assert page.locator("#verdict").inner_text() == "scored"
    assert done == sorted(done), f"progress went backwards: {done}"
    assert len(done) >= 4, f"the bar did not advance in steps: {done}"
    assert 0 < done[len(done) // 2] < 240
    assert page.locator("#score").inner_text() == "100.000"  # ACCEPTANCE.md: zero controller
    page.evaluate(
        "document.querySelectorAll('img[loading=lazy]').forEach(i => i.loading = 'eager')"
    )
    page.wait_for_function(
        "() => [...document.querySelectorAll('img.plot')].every(i => i.complete && i.naturalWidth > 0)",
        timeout=120_000,
    )
    sizes = page.eval_on_selector_all(
        "img.plot", "imgs => imgs.map(i => [i.naturalWidth, i.naturalHeight])"
    )
    assert len(sizes) == 2 + 3  # the grid, the answer times, the three worst trajectories
    assert sizes[0][1] > 1200  # 240 cells, at twice the page size
    shot(page, "submission-robo-done")
    page.goto(f"{server.url}/c/lbd2021/tracks/robo/phases/validation")
    row = page.locator("#board tbody tr").first.inner_text()
    assert "roboteers" in row
    assert row.count("100.000") == 4  # the score and the bumblebee, beetle, butterfly means
    shot(page, "leaderboard-robo")
    assert errors == [], errors
