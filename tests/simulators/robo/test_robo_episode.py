"""The Episode API the harness drives: stepping, what it reports, and how it refuses bad input."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from robo_golden import sine_controls

from simulators.bundle import RoboSystem, RoboTrack
from simulators.robo import Episode, SimulationDiverged, stepper
from tests.support.robo_episodes import run_open_loop, run_policy, zero_controller


def test_stepping_reports_the_protocol_quantities(track: RoboTrack) -> None:
    trajectory = track.trajectories_for("final")[0]
    episode = Episode(track, trajectory)
    p = episode.system.control_dim
    assert (episode.step, episode.done, episode.time) == (0, False, 0.0)
    # starts at rest on the first target point (SPEC.md 2.6)
    assert np.allclose(episode.position(), trajectory.target[0], atol=1e-12)
    assert np.array_equal(episode.observation()[:2], episode.position())
    assert np.array_equal(episode.joint_state(), trajectory.initial_state)
    for k in range(track.n_steps):
        assert episode.step == k
        assert np.array_equal(episode.target_next(), trajectory.target[k + 1])
        episode.advance(np.full(p, 0.001))
    assert episode.done
    assert episode.time == pytest.approx(2.0)
    with pytest.raises(RuntimeError, match="over"):
        episode.target_next()
    with pytest.raises(RuntimeError, match="over"):
        episode.advance(np.zeros(p))
    result = episode.result()
    assert result.positions.shape == (201, 2)
    assert result.controls.shape == (200, p)
    assert np.array_equal(result.positions[-1], episode.position())
    assert np.all(result.controls == 0.001)
    assert not result.positions.flags.writeable
    assert set(result.as_dict()) == {
        "file", "system", "kind", "loss", "dev", "scaled_dev", "ctrl", "scaled_ctrl",
    }  # fmt: skip


def test_returned_arrays_are_copies(track: RoboTrack) -> None:
    episode = Episode(track, track.trajectories[0])
    episode.observation()[:] = 99.0
    episode.position()[:] = 99.0
    episode.joint_state()[:] = 99.0
    episode.target_next()[:] = 99.0
    assert np.all(episode.observation() != 99.0)
    assert np.all(episode.target_next() != 99.0)
    assert np.all(track.trajectories[0].target[1] != 99.0)


def test_wrong_shape_is_refused_without_a_step(track: RoboTrack) -> None:
    episode = Episode(track, track.trajectories[0])
    p = episode.system.control_dim
    for bad in (np.zeros(p + 1), np.zeros((1, p)), np.zeros(0), np.float64(0.0)):
        with pytest.raises(ValueError, match=f"takes {p} controls"):
            episode.advance(bad)
    assert episode.step == 0
    with pytest.raises(RuntimeError, match="before the end"):
        episode.result()


def test_nan_control_is_simulated_as_zero_force_and_costs_nan(track: RoboTrack) -> None:
    trajectory = track.trajectories_for("final")[30]
    p = track.system(trajectory.system).control_dim
    controls = sine_controls(p)
    holed = controls.copy()
    holed[50] = np.nan
    zeroed = controls.copy()
    zeroed[50] = 0.0
    with_nan = run_open_loop(track, trajectory, holed)
    with_zero = run_open_loop(track, trajectory, zeroed)
    assert np.array_equal(with_nan.positions, with_zero.positions)
    assert math.isnan(with_nan.loss)
    assert math.isnan(with_nan.ctrl)
    assert with_nan.dev == with_zero.dev
    assert not math.isnan(with_zero.loss)


def test_open_loop_and_policy_runs_agree(track: RoboTrack) -> None:
    trajectory = track.trajectories[45]
    system = track.system(trajectory.system)
    by_policy = run_policy(track, trajectory, zero_controller(system))
    by_sequence = run_open_loop(track, trajectory, np.zeros((200, system.control_dim)))
    assert by_policy.as_dict() == by_sequence.as_dict()
    assert np.array_equal(by_policy.positions, by_sequence.positions)
    with pytest.raises(ValueError, match="controls must have shape"):
        run_open_loop(track, trajectory, np.zeros((199, system.control_dim)))


def _replace_system(track: RoboTrack, system: RoboSystem) -> RoboTrack:
    return replace(
        track, systems=tuple(system if s.name == system.name else s for s in track.systems)
    )


def test_degenerate_dynamics_are_reported_as_divergence(track: RoboTrack) -> None:
    """A nearly massless arm makes LSODA crawl; the fast driver gives up at its step cap."""
    system = track.system("great-devious-beetle")
    feather = replace(system, masses=(1e-300, 1e-300), inertias=(1e-300, 1e-300))
    trajectory = next(t for t in track.trajectories if t.system == system.name)
    episode = Episode(_replace_system(track, feather), trajectory)
    with pytest.raises(SimulationDiverged, match="no progress") as info:
        episode.advance(np.array([5.0, 5.0]))
    assert info.value.step == 0
    assert episode.step == 0


def test_overflowing_dynamics_are_reported_as_divergence(track: RoboTrack) -> None:
    """An absurd state overflows the scalar right-hand side; that is a divergence, not a crash."""
    trajectory = next(t for t in track.trajectories if t.system == "talented-ruddy-butterfly")
    absurd = replace(trajectory, initial_state=np.r_[trajectory.initial_state[:3], [1e300] * 3])
    episode = Episode(track, absurd)
    with pytest.raises(SimulationDiverged, match="step 0"):
        episode.advance(np.zeros(episode.system.control_dim))


def test_non_finite_state_is_reported_with_the_step(
    track: RoboTrack, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = []

    def nan_after_three(*args: object) -> np.ndarray:
        calls.append(1)
        state = np.array(args[1], dtype=float)
        return state if len(calls) <= 3 else np.full_like(state, np.nan)

    monkeypatch.setitem(stepper.DRIVERS, "nan_after_three", nan_after_three)
    trajectory = track.trajectories[0]
    episode = Episode(track, trajectory, driver="nan_after_three")
    p = episode.system.control_dim
    for _ in range(3):
        episode.advance(np.zeros(p))
    with pytest.raises(SimulationDiverged, match="non-finite") as info:
        episode.advance(np.zeros(p))
    assert info.value.step == 3
    assert episode.step == 3  # the failed step is not taken
