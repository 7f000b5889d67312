"""Dispatchers: how the service tells workers that an evaluation is waiting.

Delivery is a hint, never the truth: a lost message only delays an evaluation until the janitor
re-dispatches its row, and a duplicate is harmless (the claim is conditional). ``dispatch`` is
called after the transaction that queued the rows committed and must never raise or block for
long: a request that queued an evaluation has succeeded whatever happens to the message.

``track`` names the track of every id when the caller knows it (Celery routes each track to its
own queue, so only workers able to run it receive it); None means "look it up".
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol


class Dispatcher(Protocol):
    def dispatch(self, evaluation_ids: Sequence[int], track: str | None = None) -> None: ...


class NullDispatcher:
    """Dispatches nothing: workers find rows by polling (tests, API-only processes)."""

    def dispatch(self, evaluation_ids: Sequence[int], track: str | None = None) -> None:
        return None
