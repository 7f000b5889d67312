"""ACCEPTANCE.md: the all-zero controller scores 100 on every trajectory of both phases.

Computed end to end by the simulator and the loss against the shipped zero baselines (their
``zero`` dev^2 was produced by the reference with the same input), so this checks dynamics,
numerics, observation, loss and aggregation together on all 480 trajectories.

The ``.baselines`` store dev^2 rounded to 8 decimals, so even the reference's own zero run sits up
to 5e-9 away from the stored value; where dev^2 is small and the exponent e large this moves a
trajectory's loss by up to ~2e-6 below 100 (thoughtful-steel-butterfly_004: 99.9999983). Each
trajectory is therefore held to what that rounding allows (its dev^2 within half a unit of the 8th
decimal, hence its loss), and the phase score to 1e-6 (printed: 100.000).
"""

from __future__ import annotations

import math

import pytest

from simulators.bundle import RoboTrack, RoboTrajectory
from simulators.names import PhaseKind
from simulators.robo import TrajectoryResult, aggregate
from tests.support.robo_episodes import run_policy, zero_controller

#: Half a unit in the 8th decimal (the baselines' rounding), plus the simulator's own error.
DEV2_TOLERANCE = 5e-9 + 1e-10


def _zero_run(track: RoboTrack, trajectory: RoboTrajectory) -> TrajectoryResult:
    return run_policy(track, trajectory, zero_controller(track.system(trajectory.system)))


def _check_scores_hundred(trajectory: RoboTrajectory, result: TrajectoryResult) -> None:
    base = trajectory.baselines
    assert (result.ctrl, result.scaled_ctrl) == (0.0, 0.0)
    assert abs(result.dev**2 - base.zero_dev2) <= DEV2_TOLERANCE, trajectory.file
    exponent = math.log(200) / (0.5 * math.log(base.zero_dev2) - 0.5 * math.log(base.lqr_dev2))
    allowed = 100 * exponent / 2 * DEV2_TOLERANCE / base.zero_dev2 * 1.001
    assert result.loss <= 100.0
    assert result.loss == pytest.approx(100.0, abs=allowed), trajectory.file


def test_zero_controller_scores_hundred_on_one_trajectory_per_robot(track: RoboTrack) -> None:
    """The quick version: repetition 20 (a circle) of every robot."""
    for system in track.systems:
        trajectory = next(
            t for t in track.trajectories if t.system == system.name and t.repetition == 20
        )
        _check_scores_hundred(trajectory, _zero_run(track, trajectory))


@pytest.mark.slow
@pytest.mark.parametrize("phase", ["validation", "final"])
def test_zero_controller_phase_score_is_hundred(track: RoboTrack, phase: PhaseKind) -> None:
    trajectories = track.trajectories_for(phase)
    results = [_zero_run(track, t) for t in trajectories]
    for trajectory, result in zip(trajectories, results, strict=True):
        _check_scores_hundred(trajectory, result)
    score = aggregate(track, phase, results)
    assert score.n_trajectories == 240
    assert f"{score.score:.3f}" == "100.000"
    assert score.score == pytest.approx(100.0, abs=1e-6)
    for means in score.kinds.values():
        assert means.loss == pytest.approx(100.0, abs=1e-6)
        assert means.ctrl == 0.0
