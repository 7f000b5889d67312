"""The leaderboard as a pure function of a phase's evaluated submissions and its counting rule.

Rules (docs/DESIGN.md, "Rank"):

* per team, one entry counts (:class:`~leaderboard.entries.CountingRule`);
* lower scores rank higher; scores are compared at full precision, never as printed;
* equal scores share a rank (standard competition ranking: 1, 2, 2, 4), and among them the team
  whose counting submission came earlier is listed first;
* teams without a usable score (missing or NaN) come after every scored team and share the rank
  after the last scored one, listed by earlier submission.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from datetime import datetime

from leaderboard.entries import CountingRule, Entry, Ranked

__all__ = ["CountingRule", "Entry", "Ranked", "counting_entry", "rank", "standings"]


def _time_key(entry: Entry) -> tuple[datetime, int, int]:
    return (entry.submitted_at, entry.order, entry.submission_id)


def counting_entry(entries: Sequence[Entry], rule: CountingRule | str) -> Entry:
    """The entry of one team that counts under ``rule`` (``entries`` must be non-empty)."""
    if not entries:
        raise ValueError("a team without entries has no counting entry")
    rule = CountingRule(rule)
    scored = [e for e in entries if e.has_score]
    latest = max(entries, key=_time_key)
    if rule is CountingRule.SELECTED:
        selected = [e for e in entries if e.selected]
        if selected:
            return max(selected, key=_time_key)
        rule = CountingRule.LAST
    if not scored:
        return latest
    if rule is CountingRule.BEST:
        # the lowest score; among equal scores the earliest submission
        return min(scored, key=lambda e: (e.score, *_time_key(e)))
    return max(scored, key=_time_key)


def standings(scores: Sequence[float | None], counting: Iterable[int]) -> list[tuple[int, int]]:
    """The ranking rule on columns: ``(index, rank)`` of each counting entry, best first.

    ``counting`` indexes ``scores``, one index per team (its counting entry), and index order is
    the entries' time order (the tie-break): lower scores first; equal scores share a rank
    (1, 2, 2, 4), the earlier first; missing and NaN scores after every scored one, sharing the
    rank after the last scored one. Plain lists of plain values: the production board ranks
    10,000 teams with it (:mod:`server.boards.computation`), and :func:`rank` is built on it.
    """
    keyed = [
        (True, math.inf, i) if (s := scores[i]) is None or s != s else (False, s, i)
        for i in counting
    ]
    keyed.sort()
    out: list[tuple[int, int]] = []
    previous: tuple[bool, float] | None = None
    current = 0
    for position, (unscored, score, index) in enumerate(keyed, start=1):
        if (unscored, score) != previous:
            current = position
            previous = (unscored, score)
        out.append((index, current))
    return out


def rank(
    entries: Iterable[Entry],
    rule: CountingRule | str,
    *,
    submission_counts: Mapping[str, int] | None = None,
) -> list[Ranked]:
    """Rank teams: one :class:`Ranked` row per team present in ``entries``, best first.

    ``submission_counts`` (team -> count) overrides the default count, the number of the team's
    entries, e.g. to include submissions still being evaluated.
    """
    by_team: dict[str, list[Entry]] = defaultdict(list)
    for entry in entries:
        by_team[entry.team].append(entry)
    counting = sorted(
        (counting_entry(team_entries, rule) for team_entries in by_team.values()),
        key=lambda e: (*_time_key(e), e.team),
    )
    rows: list[Ranked] = []
    for index, current_rank in standings([e.score for e in counting], range(len(counting))):
        entry = counting[index]
        count = len(by_team[entry.team])
        if submission_counts is not None:
            count = submission_counts.get(entry.team, count)
        rows.append(Ranked(rank=current_rank, team=entry.team, entry=entry, submission_count=count))
    return rows
