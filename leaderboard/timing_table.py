"""The compact timing table of a ROBO submission page, read from its evaluation's provenance.

Per step, the harness splits each answer's wall time into the controller's own time (what the
budgets charge) and platform time (the machine's, not charged); provenance keeps p50/p99/max of
both per trajectory and over the whole evaluation, late steps by cause (``cpu``: the controller
was computing; ``wait``: it waited of its own accord; ``platform``: only a wall-clock rule made it
late) and the trajectories rerun because the platform stalled them. A pure function of that dict.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

__all__ = ["TimingTable", "timing_table"]

CAUSES: Final = ("cpu", "wait", "platform")
STATS: Final = ("p50", "p99", "max")


@dataclass(frozen=True)
class TimingRow:
    """One trajectory (or, for the summary, the whole evaluation)."""

    label: str
    own_ms: tuple[float | None, ...]  # p50, p99, max
    platform_ms: tuple[float | None, ...]
    late: tuple[int, ...]  # by cause, in CAUSES order
    reruns: int = 0


@dataclass(frozen=True)
class TimingTable:
    rule: str  # "own_time", or "wall_clock_2021" under --strict-2021
    summary: TimingRow
    rows: tuple[TimingRow, ...]

    @property
    def rule_text(self) -> str:
        if self.rule == "wall_clock_2021":
            return "2021 rules: budgets count the wall clock, platform time included"
        return "budgets count the controller's own time; platform time is not charged"


def _stats(value: Any) -> tuple[float | None, ...]:
    if not isinstance(value, Mapping):
        return (None, None, None)
    out: list[float | None] = []
    for key in STATS:
        v = value.get(key)
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
            out.append(float(v))
        else:
            out.append(None)
    return tuple(out)


def _late(value: Any) -> tuple[int, ...]:
    counts = value if isinstance(value, Mapping) else {}
    return tuple(int(counts.get(c, 0) or 0) for c in CAUSES)


def timing_table(provenance: Mapping[str, Any] | None) -> TimingTable | None:
    """The table, or None for an evaluation that recorded no per-step timing (CHEM, old rows)."""
    if not provenance:
        return None
    trajectories = provenance.get("trajectory_timings")
    overall = provenance.get("step_timing")
    if not isinstance(trajectories, Sequence) or not isinstance(overall, Mapping):
        return None
    rows = []
    for t in trajectories:
        if not isinstance(t, Mapping) or "own_ms" not in t:
            continue
        reruns = t.get("reruns")
        rows.append(
            TimingRow(
                label=str(t.get("trajectory", "")).removesuffix(".csv"),
                own_ms=_stats(t.get("own_ms")),
                platform_ms=_stats(t.get("platform_ms")),
                late=_late(t.get("late_by_cause")),
                reruns=len(reruns) if isinstance(reruns, Sequence) else 0,
            )
        )
    reruns = provenance.get("reruns")
    summary = TimingRow(
        label="all steps",
        own_ms=_stats(overall.get("own_ms")),
        platform_ms=_stats(overall.get("platform_ms")),
        late=_late(provenance.get("late_by_cause")),
        reruns=len(reruns) if isinstance(reruns, Sequence) else 0,
    )
    timing = provenance.get("timing")
    rule = str(timing.get("rule", "own_time")) if isinstance(timing, Mapping) else "own_time"
    return TimingTable(rule=rule, summary=summary, rows=tuple(rows))
