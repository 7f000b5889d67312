"""Track and phase names are checked once and returned typed; a wrong one is named in the error."""

from __future__ import annotations

import typing

import pytest

from sandbox.runners import names as runner_names
from simulators import bundle, names


def test_the_literals_and_their_tuples_agree() -> None:
    assert typing.get_args(names.TrackName) == names.TRACKS == ("chem", "robo")
    assert typing.get_args(names.PhaseKind) == names.PHASES == ("validation", "final")
    assert typing.get_args(names.PhaseName) == names.PHASE_SELECTORS == (*names.PHASES, "all")
    assert typing.get_args(runner_names.RunnerName) == runner_names.RUNNER_NAMES
    assert typing.get_args(runner_names.RequestedRunner) == runner_names.REQUESTED_RUNNERS
    # the bundle's names are these ones, not copies
    assert bundle.PHASES is names.PHASES
    assert bundle.TRACKS is names.TRACKS


def test_known_names_come_back_unchanged() -> None:
    for track in names.TRACKS:
        assert names.track_name(track) == track
    for phase in names.PHASES:
        assert names.phase_kind(phase) == phase
        assert names.phase_selector(phase) == phase
    assert names.phase_selector("all") == "all"


@pytest.mark.parametrize(
    ("check", "value", "expected"),
    [
        (names.track_name, "CHEM", "unknown track 'CHEM': expected one of chem, robo"),
        (names.phase_kind, "all", "unknown phase 'all': expected one of validation, final"),
        (names.phase_selector, "test", "expected one of validation, final, all"),
    ],
)
def test_an_unknown_name_is_refused_with_the_known_ones(
    check: typing.Callable[[str], str], value: str, expected: str
) -> None:
    with pytest.raises(ValueError, match=expected):
        check(value)
