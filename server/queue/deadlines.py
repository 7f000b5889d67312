"""How long each state may last (docs/DESIGN.md: "every state has a deadline")."""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Any

from server.settings import Settings

#: a row re-dispatched n times waits up to 2**n (at most this many) dispatch timeouts for the next
REDISPATCH_BACKOFF_CAP = 8


def dispatch_deadline(settings: Settings, now: datetime, redispatches: int = 0) -> datetime:
    """A queued row not claimed by then is dispatched again by the janitor.

    The wait doubles with every re-dispatch (capped): a row that is merely waiting behind a long
    queue is not re-sent every interval, while a lost message is still re-sent within minutes (and
    at once after a broker restart, see :func:`server.queue.janitor.sweep`).
    """
    factor = min(2 ** max(redispatches, 0), REDISPATCH_BACKOFF_CAP)
    return now + timedelta(seconds=settings.dispatch_timeout_seconds * factor)


def run_deadline(
    settings: Settings, track: str, budgets: dict[str, Any], now: datetime
) -> datetime:
    """A running evaluation still unfinished by then is taken away from its worker.

    ROBO: the phase's total controller budget plus slack for simulation and container start-up;
    CHEM: a fixed bound (an evaluation takes about a second).
    """
    if track == "robo":
        total = float(budgets.get("total_s") or 0.0)
        return now + timedelta(seconds=total * 1.25 + settings.robo_run_slack_seconds)
    return now + timedelta(seconds=settings.chem_run_timeout_seconds)


def lease_expiry(settings: Settings, now: datetime) -> datetime:
    return now + timedelta(seconds=settings.lease_seconds)
