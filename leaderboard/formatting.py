"""How numbers, times and durations are printed on the pages.

Scores are shown at the printed precision of their track (the 2021 evaluator printed CHEM with 4
decimals and ROBO with 3) while ranking always uses full precision; the full value is kept in the
page's ``data-`` sort keys and in a ``title`` so nobody has to trust the rounding.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from datetime import UTC, datetime, timedelta
from typing import TypeGuard

__all__ = [
    "MISSING",
    "duration",
    "full",
    "is_score",
    "iso",
    "minute_utc",
    "number",
    "precision_for",
    "relative",
    "timestamp",
]

#: Decimals the 2021 evaluator printed per track (SPEC.md 1.8 and 2.7).
TRACK_PRECISION: Mapping[str, int] = {"chem": 4, "robo": 3}
DEFAULT_PRECISION = 4
MISSING = "—"


def precision_for(track: str) -> int:
    """Printed decimals for a track; unknown tracks get :data:`DEFAULT_PRECISION`."""
    return TRACK_PRECISION.get(track, DEFAULT_PRECISION)


def is_score(value: float | None) -> TypeGuard[float]:
    """Whether ``value`` is a score: neither missing (None) nor NaN, which both rank last.

    The NaN test is ``value == value`` (NaN is the only float unequal to itself): one comparison
    where ``math.isnan`` is a call. The board's row loop (:func:`leaderboard.pages.board_lines`,
    10,000 rows a page) writes the same test inline rather than call this."""
    return value is not None and value == value


def number(value: float | None, decimals: int) -> str:
    """``value`` with ``decimals`` decimals; an em dash for a missing or non-finite value."""
    if not is_score(value):
        return MISSING
    if value in (math.inf, -math.inf):
        return "∞" if value > 0 else "−∞"
    return f"{value:.{decimals}f}"


def full(value: float | None) -> str:
    """The exact value (Python ``repr``, 17 significant digits) or an empty string."""
    if value is None:
        return ""
    return repr(float(value))


def as_utc(moment: datetime) -> datetime:
    """A timezone-aware UTC datetime; naive datetimes are taken to be UTC (as the database stores them)."""
    if moment.tzinfo is None:
        return moment.replace(tzinfo=UTC)
    return moment.astimezone(UTC)


def timestamp(moment: datetime | None) -> str:
    """``2021-11-30 14:05 UTC``: minutes are enough on a page; the exact time goes in ``datetime=``."""
    if moment is None:
        return MISSING
    return as_utc(moment).strftime("%Y-%m-%d %H:%M UTC")


def iso(moment: datetime | None) -> str:
    """ISO 8601 in UTC for ``<time datetime=...>``; empty when unknown."""
    if moment is None:
        return ""
    if moment.tzinfo is not UTC:
        moment = as_utc(moment)
    return moment.isoformat(timespec="seconds").replace("+00:00", "Z")


def minute_utc(moment: datetime | None) -> str:
    """``2021-11-30 14:05`` in UTC, or an empty string; the fast path for table cells."""
    if moment is None:
        return ""
    if moment.tzinfo is not UTC and moment.tzinfo is not None:
        moment = moment.astimezone(UTC)
    return str(moment)[:16]


def duration(delta: timedelta | float | None) -> str:
    """A short human duration: ``45 s``, ``12 min``, ``3 h 05 min``, ``2 d 4 h``."""
    if delta is None:
        return MISSING
    seconds = delta.total_seconds() if isinstance(delta, timedelta) else float(delta)
    if not math.isfinite(seconds):
        return MISSING
    sign = "−" if seconds < 0 else ""
    s = round(abs(seconds))
    if s < 60:
        return f"{sign}{s} s"
    minutes, s = divmod(s, 60)
    if minutes < 60:
        return f"{sign}{minutes} min"
    hours, minutes = divmod(minutes, 60)
    if hours < 24:
        return f"{sign}{hours} h {minutes:02d} min"
    days, hours = divmod(hours, 24)
    return f"{sign}{days} d {hours} h"


def relative(moment: datetime | None, now: datetime) -> str:
    """``in 3 h 05 min`` / ``12 min ago`` relative to ``now``."""
    if moment is None:
        return MISSING
    delta = as_utc(moment) - as_utc(now)
    if abs(delta.total_seconds()) < 1:
        return "now"
    if delta.total_seconds() > 0:
        return f"in {duration(delta)}"
    return f"{duration(-delta)} ago"
