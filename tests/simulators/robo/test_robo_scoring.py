"""Phase aggregation: the mean over exactly the phase's trajectories, per kind and per system."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import numpy as np
import pytest

from simulators.bundle import KIND_NICKNAMES, RoboTrack
from simulators.names import PhaseKind
from simulators.robo import TrajectoryResult, aggregate


def _fake_results(track: RoboTrack, phase: PhaseKind) -> list[TrajectoryResult]:
    """Results with distinct, known loss terms derived from each trajectory's sysid and repetition."""
    results = []
    for t in track.trajectories_for(phase):
        system = track.system(t.system)
        base = t.sysid + t.repetition / 100
        results.append(
            TrajectoryResult(
                file=t.file,
                system=t.system,
                kind=system.kind,
                loss=base,
                dev=2 * base,
                scaled_dev=3 * base,
                ctrl=4 * base,
                scaled_ctrl=5 * base,
                positions=np.zeros((201, 2)),
                controls=np.zeros((200, system.control_dim)),
            )
        )
    return results


@pytest.mark.parametrize("phase", ["validation", "final"])
def test_means_over_the_phase(track: RoboTrack, phase: PhaseKind) -> None:
    results = _fake_results(track, phase)
    score = aggregate(track, phase, results)
    assert score.n_trajectories == 240
    assert score.score == pytest.approx(sum(r.loss for r in results) / 240, rel=1e-14)
    assert set(score.kinds) == set(KIND_NICKNAMES.values())
    assert len(score.systems) == 12
    for name, means in score.systems.items():
        mine = [r for r in results if r.system == name]
        assert means.n_trajectories == 20
        assert means.loss == pytest.approx(sum(r.loss for r in mine) / 20, rel=1e-14)
        assert means.scaled_ctrl == pytest.approx(5 * means.loss, rel=1e-14)
    for nickname, means in score.kinds.items():
        mine = [r for r in results if KIND_NICKNAMES[r.kind] == nickname]
        assert means.n_trajectories == len(mine) == 80
        assert means.dev == pytest.approx(sum(r.dev for r in mine) / 80, rel=1e-14)
    as_dict = score.as_dict()
    assert as_dict["score"] == score.score
    assert as_dict["kinds"]["beetle"]["loss"] == score.kinds["beetle"].loss


def test_order_of_arrival_does_not_change_a_bit(track: RoboTrack) -> None:
    results = _fake_results(track, "final")
    shuffled = results[:]
    random.Random(3).shuffle(shuffled)
    assert aggregate(track, "final", shuffled) == aggregate(track, "final", results)


def test_all_phase_covers_both(track: RoboTrack) -> None:
    results = _fake_results(track, "validation") + _fake_results(track, "final")
    assert aggregate(track, "all", results).n_trajectories == 480


def test_a_nan_trajectory_makes_the_score_nan(track: RoboTrack) -> None:
    results = _fake_results(track, "final")
    results[5] = replace(results[5], loss=math.nan)
    score = aggregate(track, "final", results)
    assert math.isnan(score.score)
    assert math.isnan(score.systems[results[5].system].loss)
    assert not math.isnan(score.systems[results[-1].system].loss)


def test_result_set_must_be_exactly_the_phase(track: RoboTrack) -> None:
    results = _fake_results(track, "final")
    with pytest.raises(ValueError, match="missing"):
        aggregate(track, "final", results[1:])
    with pytest.raises(ValueError, match="two results"):
        aggregate(track, "final", [*results, results[0]])
    stranger = _fake_results(track, "validation")[0]
    with pytest.raises(ValueError, match="not scored in phase"):
        aggregate(track, "final", [*results, stranger])
    with pytest.raises(ValueError, match="belongs to"):
        aggregate(track, "final", [replace(results[0], system="other"), *results[1:]])
