"""A phase's ROBO score: the mean trajectory loss, with the per-kind and per-system means 2021 printed.

The set of results must be exactly the phase's trajectories (each once): a missing or extra
trajectory is an error, never a silently different mean. Means are taken over the values in sorted
file-name order (the order the reference runs trajectories in) with numpy's ``mean``, so a score is a
reproducible function of the per-trajectory results, independent of the order they arrive in.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from simulators.bundle import KIND_NICKNAMES, PhaseName, RoboTrack
from simulators.robo.loss import TrajectoryResult

__all__ = ["TERMS", "LossMeans", "RoboScore", "aggregate"]

TERMS: tuple[str, ...] = ("loss", "dev", "scaled_dev", "ctrl", "scaled_ctrl")


@dataclass(frozen=True)
class LossMeans:
    """Means of the loss terms over a group of trajectories (a robot kind or a system)."""

    n_trajectories: int
    loss: float
    dev: float
    scaled_dev: float
    ctrl: float
    scaled_ctrl: float

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)  # the fields, in their order


@dataclass(frozen=True)
class RoboScore:
    """The score of a phase: ``score`` = mean trajectory loss (NaN if any trajectory's loss is NaN).

    ``kinds`` is keyed by the 2021 nicknames (bumblebee, beetle, butterfly), ``systems`` by system
    name; both in first-appearance order of the sorted trajectories.
    """

    phase: str
    score: float
    kinds: Mapping[str, LossMeans]
    systems: Mapping[str, LossMeans]
    n_trajectories: int

    def as_dict(self) -> dict[str, Any]:
        return {
            "phase": self.phase,
            "score": self.score,
            "n_trajectories": self.n_trajectories,
            "kinds": {name: m.as_dict() for name, m in self.kinds.items()},
            "systems": {name: m.as_dict() for name, m in self.systems.items()},
        }


def _means(results: Sequence[TrajectoryResult]) -> LossMeans:
    values = {term: float(np.mean([getattr(r, term) for r in results])) for term in TERMS}
    return LossMeans(n_trajectories=len(results), **values)


def aggregate(track: RoboTrack, phase: PhaseName, results: Sequence[TrajectoryResult]) -> RoboScore:
    """Combine the results of every trajectory of ``phase`` (in any order) into its score."""
    expected = {t.file: t for t in track.trajectories_for(phase)}
    by_file: dict[str, TrajectoryResult] = {}
    for result in results:
        if result.file in by_file:
            raise ValueError(f"trajectory {result.file} has two results")
        trajectory = expected.get(result.file)
        if trajectory is None:
            raise ValueError(f"trajectory {result.file} is not scored in phase {phase!r}")
        if result.system != trajectory.system:
            raise ValueError(
                f"trajectory {result.file} belongs to {trajectory.system}, "
                f"the result says {result.system}"
            )
        by_file[result.file] = result
    missing = sorted(set(expected) - set(by_file))
    if missing:
        more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
        raise ValueError(
            f"phase {phase!r} needs {len(expected)} trajectories; missing {', '.join(missing[:3])}{more}"
        )
    ordered = [by_file[f] for f in sorted(by_file)]
    kinds: dict[str, list[TrajectoryResult]] = {}
    systems: dict[str, list[TrajectoryResult]] = {}
    for result in ordered:
        kinds.setdefault(KIND_NICKNAMES[result.kind], []).append(result)
        systems.setdefault(result.system, []).append(result)
    return RoboScore(
        phase=phase,
        score=float(np.mean([r.loss for r in ordered])),
        kinds={name: _means(group) for name, group in kinds.items()},
        systems={name: _means(group) for name, group in systems.items()},
        n_trajectories=len(ordered),
    )
