"""The names the packages share: tracks, phase kinds and the phase selector of a scoring run.

The database, the API and the CLI carry them as strings; :func:`track_name`, :func:`phase_kind`
and :func:`phase_selector` check such a string once and return it typed, so that the scorers
(which take the Literals) need no ``cast`` or ``type: ignore`` at their call sites.
"""

from __future__ import annotations

from typing import Literal

__all__ = [
    "PHASES",
    "PHASE_SELECTORS",
    "TRACKS",
    "PhaseKind",
    "PhaseName",
    "TrackName",
    "phase_kind",
    "phase_selector",
    "track_name",
]

TrackName = Literal["chem", "robo"]
TRACKS: tuple[TrackName, ...] = ("chem", "robo")

#: a phase of a track: the public leaderboard phase, or the final one with hidden systems
PhaseKind = Literal["validation", "final"]
PHASES: tuple[PhaseKind, ...] = ("validation", "final")

#: what a scoring run covers: one phase, or ``all`` (every system, instance or trajectory)
PhaseName = Literal["validation", "final", "all"]
PHASE_SELECTORS: tuple[PhaseName, ...] = (*PHASES, "all")


def track_name(name: str) -> TrackName:
    """``name`` as a :data:`TrackName`; ValueError naming the known tracks otherwise."""
    for track in TRACKS:
        if name == track:
            return track
    raise ValueError(f"unknown track {name!r}: expected one of {', '.join(TRACKS)}")


def phase_kind(name: str) -> PhaseKind:
    """``name`` as a :data:`PhaseKind`; ValueError naming the known phases otherwise."""
    for phase in PHASES:
        if name == phase:
            return phase
    raise ValueError(f"unknown phase {name!r}: expected one of {', '.join(PHASES)}")


def phase_selector(name: str) -> PhaseName:
    """``name`` as a :data:`PhaseName` (a phase or ``all``); ValueError otherwise."""
    for phase in PHASE_SELECTORS:
        if name == phase:
            return phase
    raise ValueError(f"unknown phase {name!r}: expected one of {', '.join(PHASE_SELECTORS)}")
