"""Printed numbers, times and durations on the pages."""

from __future__ import annotations

import math
from datetime import UTC, datetime, timedelta, timezone

from leaderboard import formatting as f


def test_number_at_precision_and_missing() -> None:
    assert f.number(0.08900573360205216, 4) == "0.0890"
    assert f.number(100.0, 3) == "100.000"
    assert f.number(None, 3) == f.MISSING
    assert f.number(math.nan, 3) == f.MISSING
    assert f.number(math.inf, 3) == "∞"
    assert f.precision_for("chem") == 4
    assert f.precision_for("robo") == 3


def test_a_score_is_neither_missing_nor_nan() -> None:
    assert f.is_score(0.0)
    assert f.is_score(-1e308)
    assert f.is_score(math.inf)  # a score (it prints as infinity), not a missing one
    assert not f.is_score(None)
    assert not f.is_score(math.nan)
    assert not f.is_score(float("-nan"))


def test_times_are_utc() -> None:
    cet = timezone(timedelta(hours=1))
    moment = datetime(2021, 11, 30, 15, 5, 59, tzinfo=cet)
    assert f.timestamp(moment) == "2021-11-30 14:05 UTC"
    assert f.iso(moment) == "2021-11-30T14:05:59Z"
    assert f.minute_utc(moment) == "2021-11-30 14:05"
    assert f.iso(datetime(2021, 1, 2, 3, 4, 5)) == "2021-01-02T03:04:05Z"  # naive = UTC
    assert f.timestamp(None) == f.MISSING
    assert f.iso(None) == ""


def test_durations_and_relative() -> None:
    assert f.duration(45) == "45 s"
    assert f.duration(timedelta(minutes=12, seconds=20)) == "12 min"
    assert f.duration(timedelta(hours=3, minutes=5)) == "3 h 05 min"
    assert f.duration(timedelta(days=2, hours=4)) == "2 d 4 h"
    now = datetime(2021, 1, 1, tzinfo=UTC)
    assert f.relative(now + timedelta(seconds=25), now) == "in 25 s"
    assert f.relative(now - timedelta(minutes=3), now) == "3 min ago"
