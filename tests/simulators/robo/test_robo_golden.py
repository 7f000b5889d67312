"""The simulator against the reference's own runs (golden/robo/*_default.csv, ACCEPTANCE.md).

Every observation entry and joint state at every grid point must match to 1e-8, driving the
files' own ``u`` columns. The prismatic ``sine`` runs ride the joint limits: they only match when the
velocity side effect of SPEC.md 2.3 is reproduced, which the last test demonstrates by breaking it.
"""

from __future__ import annotations

import numpy as np
import pytest
from robo_golden import DEFAULT_FILES, first_trajectory, read_golden, sine_controls

from simulators.bundle import FloatArray, RoboTrack
from simulators.robo import Episode
from simulators.robo.dynamics import generalised_force, model_for
from simulators.robo.kinematics import observer_for
from simulators.robo.stepper import step_lsoda

TOLERANCE = 1e-8


def test_every_robot_has_golden_runs(track: RoboTrack) -> None:
    names = {f.rsplit("_", 2)[0] for f in DEFAULT_FILES}
    assert names == {s.name for s in track.systems}
    assert len(DEFAULT_FILES) == 24 + 8  # a sine run per robot, an inside run per prismatic robot


@pytest.mark.parametrize("name", DEFAULT_FILES)
def test_golden_run_matches(track: RoboTrack, name: str) -> None:
    golden = read_golden(track, name)
    episode = Episode(track, first_trajectory(track, golden.system))
    states, observations = [episode.joint_state()], [episode.observation()]
    for u in golden.controls:
        episode.advance(u)
        states.append(episode.joint_state())
        observations.append(episode.observation())
    assert episode.done
    state_err = np.max(np.abs(np.array(states) - golden.states), axis=1)
    obs_err = np.max(np.abs(np.array(observations) - golden.observations), axis=1)
    assert state_err.max() < TOLERANCE, (
        f"joint state off by {state_err.max()} at step {state_err.argmax()}"
    )
    assert obs_err.max() < TOLERANCE, (
        f"observation off by {obs_err.max()} at step {obs_err.argmax()}"
    )


@pytest.mark.parametrize("name", [f for f in DEFAULT_FILES if "_sine_" in f])
def test_golden_controls_are_the_documented_law(track: RoboTrack, name: str) -> None:
    """The files' u columns are the README's sine law (to their 12 printed digits)."""
    golden = read_golden(track, name)
    assert np.allclose(golden.controls, sine_controls(golden.controls.shape[1]), rtol=0, atol=1e-12)


def _run_without_side_effect(track: RoboTrack, name: str) -> FloatArray:
    """The golden run with a right-hand side that cannot touch the solver's array (end-effector path)."""
    golden = read_golden(track, name)
    system = track.system(golden.system)
    model, observe = model_for(system), observer_for(system)
    x = np.array(first_trajectory(track, golden.system).initial_state)
    path = [observe(x)[:2]]
    for k, u in enumerate(golden.controls):
        rhs = model.rhs(generalised_force(system, u))
        x = step_lsoda(
            lambda t, y, rhs=rhs: rhs(t, y.copy()),
            x,
            float(track.timegrid[k]),
            float(track.timegrid[k + 1]),
            track.rtol,
            track.atol,
        )
        path.append(observe(x)[:2])
    return np.array(path)


def test_joint_limit_runs_need_the_side_effect(track: RoboTrack, golden_summary: dict) -> None:
    """Prismatic sine runs that reach the limits differ grossly once the velocity write is lost."""
    riding = [
        f
        for f in DEFAULT_FILES
        if f.endswith("bumblebee_sine_default.csv")
        and golden_summary[(f.rsplit("_", 2)[0], "sine")]["max_joint_extension_over_limit"] > 0
    ]
    assert len(riding) == 8
    worst = {
        f: float(
            np.max(
                np.abs(
                    _run_without_side_effect(track, f) - read_golden(track, f).observations[:, :2]
                )
            )
        )
        for f in riding
    }
    assert max(worst.values()) > 1.0, worst  # metres, as SPEC.md 2.3 says
    assert all(w > 1e-3 for w in worst.values()), worst
