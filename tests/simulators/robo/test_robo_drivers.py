"""The fast step driver against the reference ``solve_ivp`` call: identical to the last bit."""

from __future__ import annotations

import numpy as np
import pytest
from robo_golden import first_trajectory, sine_controls

from simulators.bundle import FloatArray, RoboTrack
from simulators.robo import Episode
from simulators.robo.dynamics import generalised_force, model_for
from simulators.robo.stepper import driver_named, step_lsoda, step_solve_ivp

# Two robots of each kind with different interfaces; great-bipedal-bumblebee and
# lush-piquant-bumblebee drive into the joint limits under the sine law.
ROBOTS = [
    "great-bipedal-bumblebee",
    "lush-piquant-bumblebee",
    "great-devious-beetle",
    "rebel-wine-beetle",
    "talented-ruddy-butterfly",
    "thoughtful-zippy-butterfly",
]


def _states(track: RoboTrack, system: str, controls: FloatArray, driver: str) -> FloatArray:
    episode = Episode(track, first_trajectory(track, system), driver=driver)
    states = [episode.joint_state()]
    for u in controls:
        episode.advance(u)
        states.append(episode.joint_state())
    return np.array(states)


@pytest.mark.parametrize("system", ROBOTS)
def test_fast_driver_is_bit_identical(track: RoboTrack, system: str) -> None:
    p = track.system(system).control_dim
    # the golden law, then a stronger, rougher law that makes LSODA reject steps and switch methods
    rng = np.random.default_rng(ROBOTS.index(system))
    controls = np.vstack([sine_controls(p)[:100], rng.uniform(-0.05, 0.05, size=(100, p))])
    fast = _states(track, system, controls, "fast")
    reference = _states(track, system, controls, "solve_ivp")
    assert np.array_equal(fast, reference)  # not allclose: bit for bit


def test_joint_limit_run_is_bit_identical_at_the_wall(track: RoboTrack) -> None:
    """A prismatic robot pushed hard into a wall, where the velocity write acts on every step."""
    system = track.system("great-piquant-bumblebee")
    controls = np.tile([0.5, 0.2], (60, 1))  # A swaps the inputs: push right and up
    fast = _states(track, system.name, controls, "fast")
    reference = _states(track, system.name, controls, "solve_ivp")
    assert np.array_equal(fast, reference)
    L, limits = np.array(system.lengths), np.array(system.joint_limits)
    extension = L + fast[:, :2]
    at_wall = extension >= limits
    assert at_wall[:, 0].sum() > 10
    assert at_wall[:, 1].sum() > 10


@pytest.mark.parametrize("step", [step_lsoda, step_solve_ivp])
def test_drivers_leave_the_callers_state_alone(track: RoboTrack, step) -> None:
    """The RHS writes into the solver's array; the caller's array must not be that array."""
    system = track.system("great-piquant-bumblebee")
    L1, L2 = system.lengths
    l1, l2 = system.joint_limits
    x = np.array([l1 - L1 + 1e-3, l2 - L2 + 1e-3, 1.0, 1.0])  # beyond both walls, moving out
    before = x.copy()
    rhs = model_for(system).rhs(generalised_force(system, np.zeros(2)))
    out = step(rhs, x, 0.0, 0.01, track.rtol, track.atol, track.t_eval_points_per_step)
    assert np.array_equal(x, before)
    assert out is not x
    assert out[2] < 1.0
    assert out[3] == 0.0


def test_unknown_driver_is_rejected(track: RoboTrack) -> None:
    with pytest.raises(ValueError, match="unknown ROBO step driver"):
        driver_named("rk4")
    with pytest.raises(ValueError, match="unknown ROBO step driver"):
        Episode(track, track.trajectories[0], driver="euler")
