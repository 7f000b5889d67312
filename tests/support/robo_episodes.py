"""In-process drivers of a ROBO :class:`~simulators.robo.Episode` for tests: a fixed control
sequence, or a policy fed as the 2021 harness feeds a controller (no rounding, no time limits),
and the all-zero input."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from simulators.bundle import FloatArray, RoboSystem, RoboTrack, RoboTrajectory
from simulators.robo import Episode, TrajectoryResult

#: ``policy(observation, position, target_next) -> u`` (the stock ``get_input`` signature, flat)
Policy = Callable[[FloatArray, FloatArray, FloatArray], FloatArray]


def run_open_loop(
    track: RoboTrack, trajectory: RoboTrajectory, controls: FloatArray, *, driver: str = "fast"
) -> TrajectoryResult:
    """Drive a trajectory with a fixed ``(200, p)`` control sequence; row k is held on step k."""
    episode = Episode(track, trajectory, driver=driver)
    controls = np.asarray(controls, dtype=np.float64)
    expected = (track.n_steps, episode.system.control_dim)
    if controls.shape != expected:
        raise ValueError(
            f"{trajectory.file}: controls must have shape {expected}, got {controls.shape}"
        )
    for u in controls:
        episode.advance(u)
    return episode.result()


def zero_controller(system: RoboSystem) -> Policy:
    """The all-zero input (the 2021 ``zero`` baseline; scores 100 on every trajectory)."""
    p = system.control_dim

    def policy(observation: FloatArray, position: FloatArray, target: FloatArray) -> FloatArray:
        return np.zeros(p)

    return policy


def run_policy(
    track: RoboTrack, trajectory: RoboTrajectory, policy: Policy, *, driver: str = "fast"
) -> TrajectoryResult:
    """Drive a trajectory with an in-process policy, fed as the 2021 harness feeds a controller.

    No rounding and no time limits: this is for tests and self-checks, not for participant code.
    """
    episode = Episode(track, trajectory, driver=driver)
    while not episode.done:
        episode.advance(policy(episode.observation(), episode.position(), episode.target_next()))
    return episode.result()
