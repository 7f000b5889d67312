"""The ROBO track: arm dynamics, observations, the reference step numerics, loss and phase scores.

The harness drives an :class:`Episode` per trajectory (observation, target, advance, result) and
combines the results with :func:`aggregate`. Numerics follow ``bundles/lbd2021/SPEC.md`` Part 2.
"""

from simulators.robo.episode import Episode, SimulationDiverged
from simulators.robo.loss import TrajectoryResult, trajectory_loss
from simulators.robo.scoring import LossMeans, RoboScore, aggregate

__all__ = [
    "Episode",
    "LossMeans",
    "RoboScore",
    "SimulationDiverged",
    "TrajectoryResult",
    "aggregate",
    "trajectory_loss",
]
