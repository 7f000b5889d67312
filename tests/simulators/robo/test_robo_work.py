"""The simulator's work bounds (simulators.robo.stepper.WorkMeter): honest controls never meet
them and get the same numbers as without them; controls that would pass one stop at the step
where it happens, with the rule; both step drivers count the same work."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from robo_golden import DEFAULT_FILES, first_trajectory, read_golden

from simulators.bundle import FloatArray, RoboTrack, RoboTrajectory
from simulators.robo import Episode, SimulationDiverged
from simulators.robo.stepper import (
    MAX_INTERNAL_STEPS,
    MAX_RHS_PER_STEP,
    MAX_RHS_PER_TRAJECTORY,
    STEP_WORK_RULE,
    TRAJECTORY_WORK_RULE,
    WorkMeter,
)
from tests.support.robo_episodes import run_policy, zero_controller

UNBOUNDED = {"per_step": 10**9, "per_trajectory": 10**12}


def _trajectory(track: RoboTrack, file: str) -> RoboTrajectory:
    return next(t for t in track.trajectories if t.file == file)


def _per_step_work(
    track: RoboTrack, trajectory: RoboTrajectory, policy: Callable[[int], FloatArray], steps: int
) -> list[int]:
    """What each step costs with no bound in the way."""
    episode = Episode(track, trajectory, work=WorkMeter(**UNBOUNDED))
    out = []
    for k in range(steps):
        before = episode.work.used
        episode.advance(policy(k))
        out.append(episode.work.used - before)
    return out


def _drive(episode: Episode, policy: Callable[[int], FloatArray]) -> None:
    while not episode.done:
        episode.advance(policy(episode.step))


def test_the_bounds_leave_room_over_honest_work(track: RoboTrack) -> None:
    """The zero input on one trajectory of every robot, and the golden runs: far under."""
    for system in track.systems:
        trajectory = next(t for t in track.trajectories if t.system == system.name)
        episode = Episode(track, trajectory)
        while not episode.done:
            episode.advance(np.zeros(system.control_dim))
        assert 0 < episode.work.used < MAX_RHS_PER_TRAJECTORY / 50, system.name
        assert episode.work.peak_step < MAX_RHS_PER_STEP / 200, system.name
    for name in DEFAULT_FILES:
        golden = read_golden(track, name)
        episode = Episode(track, first_trajectory(track, golden.system))
        for u in golden.controls:
            episode.advance(u)
        assert episode.work.used < MAX_RHS_PER_TRAJECTORY / 40, name


@pytest.mark.parametrize("file", ["great-piquant-bumblebee_000.csv", "rebel-wine-beetle_020.csv"])
def test_a_bound_that_is_not_met_changes_no_number(track: RoboTrack, file: str) -> None:
    trajectory = _trajectory(track, file)
    policy = zero_controller(track.system(trajectory.system))
    bounded = run_policy(track, trajectory, policy)
    free = Episode(track, trajectory, work=WorkMeter(**UNBOUNDED))
    while not free.done:
        free.advance(policy(free.observation(), free.position(), free.target_next()))
    assert np.array_equal(bounded.positions, free.result().positions)
    assert bounded.loss == free.result().loss


@pytest.mark.parametrize("driver", ["fast", "solve_ivp"])
def test_a_step_over_its_bound_is_not_taken_and_names_the_rule(
    track: RoboTrack, driver: str
) -> None:
    trajectory = _trajectory(track, "rebel-vivacious-beetle_000.csv")
    forces = lambda k: np.full(2, 1e6)  # noqa: E731 - at the clip: costly steps
    work = _per_step_work(track, trajectory, forces, 10)
    bound = max(work[:5]) - 1  # the costliest of the first five steps does not fit
    failing = work.index(bound + 1)
    episode = Episode(track, trajectory, driver=driver, work=WorkMeter(per_step=bound))
    for k in range(failing):
        episode.advance(forces(k))
    state = episode.joint_state()
    with pytest.raises(SimulationDiverged) as info:
        episode.advance(forces(failing))
    assert (info.value.rule, info.value.step) == (STEP_WORK_RULE, failing)
    assert f"more than {bound:,} evaluations" in str(info.value)
    assert episode.step == failing  # not taken
    assert np.array_equal(episode.joint_state(), state)


@pytest.mark.parametrize("driver", ["fast", "solve_ivp"])
def test_a_trajectory_over_its_bound_stops_where_the_sum_passes_it(
    track: RoboTrack, driver: str
) -> None:
    trajectory = _trajectory(track, "talented-ruddy-butterfly_000.csv")
    zero = lambda k: np.zeros(3)  # noqa: E731
    work = _per_step_work(track, trajectory, zero, 200)
    bound = sum(work) // 2
    failing = int(np.argmax(np.cumsum(work) > bound))
    episode = Episode(track, trajectory, driver=driver, work=WorkMeter(per_trajectory=bound))
    with pytest.raises(SimulationDiverged) as info:
        _drive(episode, zero)
    assert (info.value.rule, info.value.step) == (TRAJECTORY_WORK_RULE, failing)
    assert episode.work.used == sum(work[:failing]) <= bound
    assert f"more than {bound:,} evaluations" in str(info.value)


def test_both_drivers_count_the_same_work(track: RoboTrack) -> None:
    for file in ("great-piquant-bumblebee_000.csv", "talented-ruddy-butterfly_000.csv"):
        trajectory = _trajectory(track, file)
        p = track.system(trajectory.system).control_dim
        runs = {}
        for driver in ("fast", "solve_ivp"):
            episode = Episode(track, trajectory, driver=driver)
            for k in range(60):
                episode.advance(np.full(p, 0.3 * (-1) ** (k // 7)))
            runs[driver] = (episode.work.used, episode.work.peak_step)
        assert runs["fast"] == runs["solve_ivp"], file


def test_a_crawling_step_is_stopped_by_the_internal_step_bound(track: RoboTrack) -> None:
    """Full force flipped every three steps slams a prismatic arm between its limits until the
    integration at the wall crawls (the corpus case joint_limit_crawl)."""
    trajectory = _trajectory(track, "great-piquant-bumblebee_000.csv")
    episode = Episode(track, trajectory)
    with pytest.raises(SimulationDiverged) as info:
        _drive(episode, lambda k: np.full(2, 1e6 * (-1) ** (k // 3)))
    assert info.value.rule == STEP_WORK_RULE
    assert f"{MAX_INTERNAL_STEPS:,} internal steps" in str(info.value)
    assert episode.work.peak_step < MAX_RHS_PER_STEP  # the other steps were within bounds


def test_bounds_must_be_positive() -> None:
    with pytest.raises(ValueError, match="positive"):
        WorkMeter(per_step=0)
