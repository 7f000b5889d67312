"""The leaderboard page as data: what one track/phase page shows, built from ranked rows.

The service ranks (``leaderboard.ranking``) and fetches; this module decides what is shown. A hidden
phase carries no rows at all — the template cannot leak what it is never given.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from datetime import datetime

from leaderboard.entries import Ranked

__all__ = [
    "Board",
    "BoardRow",
    "Column",
    "PhaseTab",
    "board_rows",
    "chem_system_columns",
    "robo_kind_columns",
]


@dataclass(frozen=True)
class Column:
    """An extra score column (a robot kind for ROBO, a system for CHEM)."""

    key: str
    label: str
    description: str = ""


@dataclass(frozen=True)
class BoardRow:
    """One team on the board. ``rank`` is shared by ties; ``score`` is at full precision."""

    rank: int | None
    team: str
    score: float | None
    columns: tuple[float | None, ...]
    submissions: int
    submitted_at: datetime | None
    submission_id: int | str | None = None


@dataclass(frozen=True)
class PhaseTab:
    """A link to another track/phase board in the page's navigation."""

    track: str
    phase: str
    label: str
    hidden: bool = False
    competition: str = ""  # its competition's slug


@dataclass(frozen=True)
class Board:
    """Everything a leaderboard page renders.

    ``hidden`` phases (final scores before publication) carry no rows: :meth:`hide` drops them.
    ``active`` counts queued and running evaluations of the phase; while it is non-zero the page
    refreshes itself.
    """

    competition: str
    track: str
    phase: str
    title: str
    columns: tuple[Column, ...]
    rows: tuple[BoardRow, ...]
    precision: int
    score_label: str = "Score"
    score_description: str = ""
    counting_rule: str = "best"
    hidden: bool = False
    hidden_message: str = ""
    active: int = 0
    version: str = ""
    updated_at: datetime | None = None
    query: str = ""
    tabs: tuple[PhaseTab, ...] = field(default_factory=tuple)
    total_rows: int | None = None
    slug: str = ""  # the competition's, for its URLs (``competition`` is its title)

    def hide(self, message: str) -> Board:
        """The same board with every score removed and ``message`` saying why."""
        return replace(self, hidden=True, hidden_message=message, rows=(), total_rows=0)

    def search(self, query: str) -> Board:
        """Rows whose team name contains ``query`` (case-insensitive); ranks stay as they were."""
        needle = query.strip().casefold()
        total = len(self.rows) if self.total_rows is None else self.total_rows
        if not needle:
            return replace(self, query="", total_rows=total)
        rows = tuple(r for r in self.rows if needle in r.team.casefold())
        return replace(self, query=query.strip(), rows=rows, total_rows=total)


def board_rows(
    ranked: Iterable[Ranked], columns: Sequence[Column], *, link: bool = True
) -> tuple[BoardRow, ...]:
    """Board rows from the ranking's output; ``columns`` picks the entry columns shown, in order.

    ``link=False`` leaves out the links to submissions (for viewers who may not open them).
    """
    keys = [c.key for c in columns]
    return tuple(
        BoardRow(
            rank=r.rank,
            team=r.team,
            score=r.score,
            columns=tuple(r.entry.columns.get(k) for k in keys),
            submissions=r.submission_count,
            submitted_at=r.entry.submitted_at,
            submission_id=r.entry.submission_id if link else None,
        )
        for r in ranked
    )


def robo_kind_columns(kinds: Sequence[tuple[str, str]]) -> tuple[Column, ...]:
    """Columns for the per-kind mean losses the 2021 ROBO evaluator printed (kind, nickname)."""
    return tuple(
        Column(key=kind, label=nickname.capitalize(), description=f"mean loss on {kind} robots")
        for kind, nickname in kinds
    )


def chem_system_columns(systems: Sequence[str]) -> tuple[Column, ...]:
    """Columns for the per-system mean J_dev + J_ctrl of a CHEM phase."""
    return tuple(
        Column(
            key=name,
            label=name.replace("system_", "S"),
            description=f"{name}: mean J_dev + J_ctrl",
        )
        for name in systems
    )
