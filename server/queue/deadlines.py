"""How long each state may last (docs/DESIGN.md: "every state has a deadline")."""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Any

from server.settings import Settings


def dispatch_deadline(settings: Settings, now: datetime) -> datetime:
    """A queued row not claimed by then is dispatched again by the janitor."""
    return now + timedelta(seconds=settings.dispatch_timeout_seconds)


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
