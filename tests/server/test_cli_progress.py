"""The polling loop behind ``lbd status --watch`` and ``lbd rerun``: it returns the fetch that
finished, gives up after ``--timeout`` with the caller's message, and never floods a log."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from server.cli.api_client import GaveUp
from server.cli.progress import Reading, poll


def _reader(total: int) -> Callable[[int], Reading]:
    def read(done: int) -> Reading:
        return Reading(done, total, "running", done >= total)

    return read


def test_poll_returns_the_fetch_that_finished_and_logs_each_change_once(
    capsys: pytest.CaptureFixture[str],
) -> None:
    readings = iter([0, 0, 1, 1, 1, 3, 99])
    last = poll(lambda: next(readings), _reader(3), lambda d: f"gave up at {d}", 0.0, None)

    assert last == 3
    lines = capsys.readouterr().err.splitlines()
    # stderr is not a terminal here: one line per distinct figure, none for repeats
    assert [line.split("] ")[1].split(" ")[0] for line in lines] == ["0/3", "1/3", "3/3"]
    assert next(readings) == 99  # nothing fetched after the finishing reading


def test_poll_gives_up_after_the_timeout_with_the_callers_message() -> None:
    fetches = 0

    def fetch() -> int:
        nonlocal fetches
        fetches += 1
        return 1

    with pytest.raises(GaveUp, match="gave up at 1/5"):
        poll(fetch, _reader(5), lambda d: f"gave up at {d}/5", 0.01, 0.05)
    assert fetches >= 2
