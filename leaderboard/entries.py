"""What the ranking consumes and produces: one row per evaluated submission, one row per ranked team.

These are plain frozen dataclasses so the API, the pages and the tests can build them from anything
(database rows, JSON, literals) without this package knowing where they came from.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime
from enum import StrEnum

__all__ = ["CountingRule", "Entry", "Ranked"]


class CountingRule(StrEnum):
    """Which of a team's submissions counts for the leaderboard of a phase.

    * ``best``: the lowest score (scores are losses: lower is better);
    * ``last``: the most recent submission that has a score;
    * ``selected``: the submission the team selected; without a selection, as ``last``.

    Whatever the rule, a team without any usable score is still listed (ranked last) with its most
    recent submission.
    """

    BEST = "best"
    LAST = "last"
    SELECTED = "selected"


@dataclass(frozen=True)
class Entry:
    """One evaluated submission of a team: the ranking's input.

    ``score`` is ``None`` when the evaluation produced none (a verdict other than scored); a NaN
    score is treated the same way. ``columns`` carries per-kind / per-system figures through to the
    output untouched. ``order`` breaks ties between submissions made in the same instant (use the
    submission id).
    """

    team: str
    submission_id: int
    submitted_at: datetime
    score: float | None
    selected: bool = False
    columns: Mapping[str, float | None] = field(default_factory=dict)
    order: int = 0

    @property
    def has_score(self) -> bool:
        return self.score is not None and not math.isnan(self.score)


@dataclass(frozen=True)
class Ranked:
    """One leaderboard row: the team's counting entry and its rank (1-based; ties share a rank)."""

    rank: int
    team: str
    entry: Entry
    submission_count: int

    @property
    def score(self) -> float | None:
        return self.entry.score if self.entry.has_score else None
