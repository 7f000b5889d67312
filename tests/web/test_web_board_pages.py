"""The leaderboard page's cached board (server.boards.cache.BoardPages): computed once per board generation,
never stale after a change, kept apart per viewer class, honest about hidden phases, and the
counted submission's count and time on the row."""

from __future__ import annotations

import re
import threading
import time

from conftest import AJOO, Site, csrf_of, valid_page
from fastapi.testclient import TestClient
from markupsafe import Markup

from leaderboard.board import Board
from server.app import create_app
from server.boards.cache import BoardPage, BoardPages
from server.db.models import Submission

BOARD = "/c/lbd2021/tracks/chem/phases/validation"


def upload(client: TestClient, phase: str, data: bytes) -> int:
    response = client.post(
        f"/me/tracks/chem/phases/{phase}/submissions",
        data={"csrf": csrf_of(client.get("/me").text)},
        files={"file": ("s.csv", data, "text/csv")},
    )
    assert response.status_code == 303, response.text[:2000]
    return int(response.headers["location"].rsplit("/", 1)[1])


def zero_controls() -> bytes:
    """Ajoo's rows with every U written as 0 (ACCEPTANCE.md: validation 0.945252)."""
    lines = AJOO.read_text().splitlines()
    header = lines[0].split(",")
    u = [i for i, name in enumerate(header) if re.fullmatch(r"U\d", name)]
    out = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        out.append(",".join("0" if i in u and cells[i] else c for i, c in enumerate(cells)))
    return ("\n".join(out) + "\n").encode()


def row_of(html: str, team: str) -> str:
    for row in re.findall(r"<tr><td>.*?</tr>", html):
        if f">{team}</a></th>" in row:
            return str(row)
    raise AssertionError(f"{team} is not on the board")


def pages_of(client: TestClient) -> BoardPages:
    found = client.app.state.board_pages  # type: ignore[attr-defined]
    assert isinstance(found, BoardPages)
    return found


def test_one_computation_per_generation_and_every_change_shows_at_once(site: Site) -> None:
    anon = site.client()
    alice = site.client("alice")  # another app: like another API process, its own cache
    first = upload(alice, "validation", AJOO.read_bytes())
    site.run_queue()

    board = valid_page(anon.get(BOARD))
    assert valid_page(anon.get(BOARD)) == board
    cache = pages_of(anon)
    assert (cache.misses, cache.hits) == (1, 1)
    row = row_of(board, "Team &lt;Alice&gt; &amp; co")
    cells = re.findall(r'<td class="num">([^<]*)</td>', row)
    assert cells[0] == "0.0841"
    assert cells[-1] == "1"  # submissions
    with site.ctx.db.read() as session:
        counted = session.get(Submission, first)
        assert counted is not None
        at = counted.created_at
    assert f'<time datetime="{at.strftime("%Y-%m-%dT%H:%M")}' in row
    assert f">{at.strftime('%Y-%m-%d %H:%M')}</time>" in row

    # a worse second submission, still queued: counted at once, and the page says it is live
    upload(alice, "validation", zero_controls())
    live = valid_page(anon.get(BOARD))
    assert cache.misses == 2
    row = row_of(live, "Team &lt;Alice&gt; &amp; co")
    assert re.findall(r'<td class="num">([^<]*)</td>', row)[-1] == "2"
    assert 'data-live-active="1"' in live
    assert 'id="live-note">1 evaluation queued or running' in live
    # evaluated: the best submission still counts, with its own time; the page is quiet again
    site.run_queue()
    done = valid_page(anon.get(BOARD))
    row = row_of(done, "Team &lt;Alice&gt; &amp; co")
    assert re.findall(r'<td class="num">([^<]*)</td>', row)[0] == "0.0841"
    assert f">{at.strftime('%Y-%m-%d %H:%M')}</time>" in row
    assert 'data-live-active="0"' in done
    # the status the page polls agrees with the version the page was rendered with
    version = re.search(r'data-live-version="([0-9a-f]+)"', done)
    assert version is not None
    assert anon.get(f"{BOARD}/status.json").json() == {"active": 0, "version": version.group(1)}

    # searching reuses the cached board (no new computation) and still works without script
    searched = valid_page(anon.get(BOARD, params={"q": "alice"}))
    assert "1 of 1 team" in searched
    assert valid_page(anon.get(BOARD, params={"q": "nobody"})).count("No team matches") == 1
    assert cache.misses == 3


def test_a_hidden_phase_cached_for_an_organizer_stays_hidden_for_everyone_else(site: Site) -> None:
    alice = site.client("alice")
    sid = upload(alice, "final", AJOO.read_bytes())
    site.run_queue()
    app = create_app(site.settings, context=site.ctx)  # one process's cache, two viewers
    olga, anon = TestClient(app, follow_redirects=False), TestClient(app, follow_redirects=False)
    site.clients += [olga, anon]
    assert olga.post("/sign-in", data={"token": site.tokens["olga"]}).status_code == 303
    assert ">0.0890<" in valid_page(olga.get("/c/lbd2021/tracks/chem/phases/final"))
    hidden = valid_page(anon.get("/c/lbd2021/tracks/chem/phases/final"))
    assert "Scores are hidden" in hidden
    assert re.findall(r"\b\d+\.\d{3,}\b", hidden) == []
    assert f"/submissions/{sid}" not in hidden
    assert pages_of(anon).misses == 2  # organizer and public boards are separate entries


def test_the_cache_can_be_turned_off(site: Site) -> None:
    site.ctx.boards.enabled = False  # what LBD_LEADERBOARD_CACHE=false sets
    anon = site.client()
    anon.get(BOARD)
    anon.get(BOARD)
    assert (pages_of(anon).hits, pages_of(anon).misses) == (0, 0)


def entry(generation: int, label: str = "") -> BoardPage:
    board = Board("c", "chem", "validation", label or "t", (), (), 4)
    return BoardPage(generation, board, Markup(label))


def test_entries_are_served_only_at_their_generation_or_later() -> None:
    cache = BoardPages()
    built: list[int] = []

    def build(generation: int) -> BoardPage:
        built.append(generation)
        return entry(generation, f"g{generation}")

    assert cache.get("k", 3, lambda: build(3)).region == "g3"
    assert cache.get("k", 3, lambda: build(3)).region == "g3"
    assert cache.get("k", 2, lambda: build(2)).region == "g3"  # newer than asked: fine
    assert cache.get("k", 4, lambda: build(4)).region == "g4"  # older than asked: rebuilt
    assert cache.get("other", 4, lambda: build(4)).region == "g4"
    assert built == [3, 4, 4]


def test_concurrent_misses_compute_once() -> None:
    cache = BoardPages()
    calls: list[int] = []

    def slow() -> BoardPage:
        calls.append(1)
        time.sleep(0.05)
        return entry(1)

    threads = [threading.Thread(target=cache.get, args=("k", 1, slow)) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1
    assert (cache.misses, cache.hits) == (1, 7)


def test_least_recently_used_boards_are_dropped() -> None:
    cache = BoardPages(max_entries=2)
    built: list[str] = []

    def get(key: str) -> None:
        def build() -> BoardPage:
            built.append(key)
            return entry(1)

        cache.get(key, 1, build)

    for key in ("a", "b", "a", "c", "a", "b"):  # c pushes out b, the least recently used
        get(key)
    assert built == ["a", "b", "c", "b"]
