"""Dispatchers: how the service tells workers that an evaluation is waiting.

Delivery is a hint, never the truth: a lost message only delays an evaluation until the janitor
re-dispatches its row, and a duplicate is harmless (the claim is conditional).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol


class Dispatcher(Protocol):
    def dispatch(self, evaluation_ids: Sequence[int]) -> None: ...


class NullDispatcher:
    """Dispatches nothing: workers find rows by polling (tests, API-only processes)."""

    def dispatch(self, evaluation_ids: Sequence[int]) -> None:
        return None


class RecordingDispatcher:
    """Remembers what was dispatched (tests)."""

    def __init__(self) -> None:
        self.dispatched: list[int] = []

    def dispatch(self, evaluation_ids: Sequence[int]) -> None:
        self.dispatched.extend(evaluation_ids)
