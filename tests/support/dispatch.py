"""A dispatcher that remembers what it was told instead of telling any worker (tests)."""

from __future__ import annotations

from collections.abc import Sequence


class RecordingDispatcher:
    """Remembers the evaluation ids dispatched, and the track named with each."""

    def __init__(self) -> None:
        self.dispatched: list[int] = []
        self.tracks: list[str | None] = []

    def dispatch(self, evaluation_ids: Sequence[int], track: str | None = None) -> None:
        self.dispatched.extend(evaluation_ids)
        self.tracks.extend(track for _ in evaluation_ids)
