"""The leaderboard cache is never stale: after every kind of change a board can see, the next GET
shows it, while unchanged boards are served from the cache; gzip, ETag and 304; the cache's
single computation under concurrency; the generation reader."""

from __future__ import annotations

import gzip
import threading
import time
from collections.abc import Callable
from datetime import timedelta
from typing import Any

import pytest
from conftest import ChemFiles, run_queue, upload
from fastapi.testclient import TestClient
from tests_server_helpers import auth

from sandbox.verdicts import Verdict
from server.boards import generation
from server.boards.cache import BoardCache, CachedBody
from server.boards.generation_reads import GenerationReader
from server.db.base import utcnow
from server.db.engine import Database
from server.evaluation.job import EvaluationJob
from server.evaluation.outcome import Outcome, SystemOutcome
from server.queue import janitor, leases
from server.settings import Settings


def scored_by(values: dict[int, float]) -> Callable[..., Outcome]:
    """A fake evaluator: submission id -> score (these tests are about caching, not numerics)."""

    def evaluate(job: EvaluationJob, progress: Any, should_stop: Any) -> Outcome:
        value = values[job.submission_id]
        return Outcome(
            verdict=Verdict.SCORED,
            score=value,
            systems=(SystemOutcome(system="system_01", score=value),),
        )

    return evaluate


class Boards:
    def __init__(self, client: TestClient, phase: int) -> None:
        self.client = client
        self.phase = phase
        self.cache: BoardCache = client.app.state.ctx.boards  # type: ignore[attr-defined]

    def get(self, token: str | None = None) -> dict[str, Any]:
        headers = auth(token) if token else {}
        response = self.client.get(f"/api/v1/phases/{self.phase}/leaderboard", headers=headers)
        assert response.status_code == 200, response.text
        body: dict[str, Any] = response.json()
        return body

    def rows(self) -> list[tuple[str, float | None, int]]:
        return [(r["team"], r["score"], r["submission_count"]) for r in self.get()["rows"]]

    def unchanged(self) -> None:
        """Asking again without a change is a cache hit and shows the same board."""
        before, hits, misses = self.get(), self.cache.hits, self.cache.misses
        assert self.get() == before
        assert (self.cache.hits, self.cache.misses) == (hits + 1, misses)


def test_every_change_shows_at_once_and_nothing_else_recomputes(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    phase = competition[("chem", "validation")]
    boards = Boards(client, phase)
    a, b = make_user("a", "Alpha"), make_user("b", "Beta")
    assert boards.rows() == []
    boards.unchanged()

    a1 = upload(client, a, phase, chem_files.ajoo).json()["id"]  # an upload: pending + count
    assert boards.get()["active"] == 1
    boards.unchanged()
    b1 = upload(client, b, phase, chem_files.zero).json()["id"]
    values = {a1: 0.5, b1: 0.25}
    run_queue(db, settings, evaluate=scored_by(values))  # results recorded
    assert boards.rows() == [("Beta", 0.25, 1), ("Alpha", 0.5, 1)]
    assert boards.get()["active"] == 0
    boards.unchanged()

    a2 = upload(client, a, phase, chem_files.zero).json()["id"]
    values[a2] = 0.1
    assert boards.rows() == [("Beta", 0.25, 1), ("Alpha", 0.5, 2)]  # counted, not yet scored
    run_queue(db, settings, evaluate=scored_by(values))
    assert boards.rows() == [("Alpha", 0.1, 2), ("Beta", 0.25, 1)]
    boards.unchanged()

    org = auth(organizer)
    assert client.post(f"/api/v1/submissions/{a2}/disqualify", json={"reason": "x"},
                       headers=org).status_code == 200  # fmt: skip
    assert boards.rows() == [("Beta", 0.25, 1), ("Alpha", 0.5, 2)]
    boards.unchanged()

    assert client.post(f"/api/v1/submissions/{b1}/cancel", json={"refund": True},
                       headers=org).status_code == 200  # fmt: skip
    assert boards.rows() == [("Alpha", 0.5, 2)]
    boards.unchanged()

    client.patch(f"/api/v1/phases/{phase}", json={"counting_rule": "last"}, headers=org)
    assert boards.get()["counting_rule"] == "last"
    boards.unchanged()

    # a rerun with other numbers, then its promotion: the official set changes
    values.update({a1: 0.75})
    rs = client.post(f"/api/v1/phases/{phase}/reruns", json={"submissions": [a1]},
                     headers=org).json()  # fmt: skip
    assert boards.rows() == [("Alpha", 0.5, 2)]  # not official yet
    run_queue(db, settings, evaluate=scored_by(values))
    assert boards.rows() == [("Alpha", 0.5, 2)]
    assert client.post(f"/api/v1/result-sets/{rs['id']}/promote", headers=org).status_code == 200
    board = boards.get()
    assert board["result_set_id"] == rs["id"]
    assert [(r["team"], r["score"]) for r in board["rows"]] == [("Alpha", 0.75)]
    boards.unchanged()


def test_a_selection_shows_at_once(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    phase = competition[("chem", "validation")]
    boards = Boards(client, phase)
    token = make_user("a", "Alpha")
    a1 = upload(client, token, phase, chem_files.ajoo).json()["id"]
    a2 = upload(client, token, phase, chem_files.zero).json()["id"]
    run_queue(db, settings, evaluate=scored_by({a1: 0.5, a2: 0.1}))
    client.patch(f"/api/v1/phases/{phase}", json={"counting_rule": "selected"},
                 headers=auth(organizer))  # fmt: skip
    assert boards.rows() == [("Alpha", 0.1, 2)]  # nothing selected: the last one counts
    boards.unchanged()
    for sid, score in ((a1, 0.5), (a2, 0.1)):
        selected = client.post(f"/api/v1/submissions/{sid}/select", headers=auth(token))
        assert selected.status_code == 200, selected.text
        assert boards.rows() == [("Alpha", score, 2)]
        boards.unchanged()


def test_publication_and_visibility_show_at_once(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    final = competition[("chem", "final")]
    boards = Boards(client, final)
    token = make_user("a", "Alpha")
    sid = upload(client, token, final, chem_files.ajoo).json()["id"]
    run_queue(db, settings, evaluate=scored_by({sid: 0.3}))
    assert boards.get()["hidden"] is True
    assert boards.get(organizer)["rows"][0]["score"] == 0.3  # organizers: their own entry
    boards.unchanged()
    client.post(f"/api/v1/phases/{final}/publish", headers=auth(organizer))
    assert boards.get()["rows"][0]["score"] == 0.3
    client.post(f"/api/v1/phases/{final}/publish?published=false", headers=auth(organizer))
    assert boards.get()["hidden"] is True
    client.patch(f"/api/v1/phases/{final}", json={"visibility": "public"}, headers=auth(organizer))
    assert boards.get()["hidden"] is False


def test_a_failed_evaluation_shows_at_once(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    phase = competition[("chem", "validation")]
    boards = Boards(client, phase)
    upload(client, make_user("a", "Alpha"), phase, chem_files.ajoo)
    assert boards.get()["active"] == 1
    now = utcnow()
    for attempt in range(settings.max_attempts):  # the worker dies every time
        with db.write() as session:
            assert leases.claim(session, settings, worker_id=f"w{attempt}", tracks=("chem",),
                                now=now) is not None  # fmt: skip
        boards.unchanged()  # a claim changes nothing a board shows
        now += timedelta(seconds=settings.lease_seconds + 1)
        with db.write() as session:
            janitor.sweep(session, settings, now=now)
    assert boards.get()["active"] == 0  # worker_lost: done, platform_error
    assert [(r["team"], r["score"]) for r in boards.get()["rows"]] == [("Alpha", None)]


def test_gzip_etag_and_not_modified(
    client: TestClient,
    competition: dict[tuple[str, str], int],
) -> None:
    phase = competition[("chem", "validation")]
    cache: BoardCache = client.app.state.ctx.boards  # type: ignore[attr-defined]
    url = f"/api/v1/phases/{phase}/leaderboard"
    plain = client.get(url, headers={"Accept-Encoding": "identity"})
    etag = plain.headers["etag"]
    assert plain.headers.get("content-encoding") is None
    assert client.get(url, headers={"If-None-Match": etag}).status_code == 304
    entry = cache.cached((phase, None, False), 0)
    assert entry is not None
    assert gzip.decompress(entry.gzipped()) == entry.body == plain.content
    big = CachedBody.of(1, b'{"rows": [' + b'{"team": "x"},' * 200 + b"{}]}")
    assert len(big.gzipped()) < len(big.body) / 10
    missing = client.get("/api/v1/phases/999999/leaderboard")
    assert missing.status_code == 404
    assert missing.json()["code"] == "phase_not_found"


def test_one_computation_for_concurrent_misses_and_no_step_back() -> None:
    cache = BoardCache()
    calls = []

    def build() -> bytes:
        calls.append(1)
        time.sleep(0.2)
        return b"board-at-5"

    results: list[bytes] = []
    threads = [
        threading.Thread(target=lambda: results.append(cache.get("k", 5, build).body))
        for _ in range(20)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results == [b"board-at-5"] * 20
    assert len(calls) == 1
    assert cache.cached("k", 5) is not None
    assert cache.cached("k", 6) is None  # a newer generation is never answered by an older board
    assert cache.get("k", 4, lambda: b"older").body == b"board-at-5"  # newer serves older asks
    cache.get("k", 7, lambda: b"board-at-7")
    assert cache.cached("k", 7) is not None
    off = BoardCache(enabled=False)
    assert off.get("k", 1, lambda: b"a").body == b"a"
    assert off.get("k", 1, lambda: b"b").body == b"b"


def test_generation_reader_follows_bumps_and_recovers(
    db: Database, competition: dict[tuple[str, str], int]
) -> None:
    phase = competition[("chem", "validation")]
    reader = GenerationReader(db.engine)
    start = reader.read(phase)
    with db.write() as session:
        generation.bump(session, phase)
        generation.bump(session, phase)
    assert reader.read(phase) == start + 2
    with db.read() as session:
        assert generation.read(session, phase) == start + 2
    reader._connection().driver_connection.close()  # the connection breaks
    with pytest.raises(Exception):  # noqa: B017,PT011 (driver-specific error)
        reader.read(phase)
    assert reader.read(phase) == start + 2  # reconnected
    assert reader.read(987654) == 0  # a phase never bumped
    reader.close()
