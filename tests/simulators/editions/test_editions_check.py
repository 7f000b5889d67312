"""``lbd bundle check``: the zero input against the oracle on every CHEM instance and ROBO target."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from simulators.bundle import Bundle, load_bundle, write_manifest
from simulators.chem.scoring import score_controls
from simulators.editions.check import check_bundle, report_lines


@pytest.fixture(scope="module")
def report(edition7: Bundle):  # type: ignore[no-untyped-def]
    return check_bundle(edition7, chem_iterations=2)


def test_robo_zero_scores_100_and_the_oracle_1(report, edition7: Bundle) -> None:  # type: ignore[no-untyped-def]
    for phase in ("validation", "final"):
        assert report.phases["robo"][phase]["zero"] == pytest.approx(100.0, abs=1e-9)
        assert report.phases["robo"][phase]["oracle"] == pytest.approx(1.0, abs=1e-12)
    robots = [s for s in report.systems if s.track == "robo"]
    assert [s.name for s in robots] == [s.name for s in edition7.robo.systems]
    for s in robots:
        assert s.n == 20
        assert s.extra["deviation_ratio"].min > 1.0  # the oracle beats doing nothing everywhere


def test_chem_oracle_beats_zero_controls_on_every_system(report, edition7: Bundle) -> None:  # type: ignore[no-untyped-def]
    chem = edition7.chem
    zero = score_controls(chem, np.zeros((len(chem.instances), 8)), "final").score
    assert report.phases["chem"]["final"]["zero"] == pytest.approx(zero, rel=1e-12)
    for s in (s for s in report.systems if s.track == "chem"):
        assert s.oracle.mean < s.zero.mean / 2, s
        assert s.oracle.max <= s.zero.max
    assert report.warnings == []


def test_report_lines_show_the_spread(report) -> None:  # type: ignore[no-untyped-def]
    text = "\n".join(report_lines(report))
    assert "ROBO final      zero   100.000   oracle     1.000" in text
    assert "no warnings" in text


def test_stale_baselines_are_reported(edition7: Bundle, tmp_path: Path) -> None:
    root = tmp_path / "stale"
    shutil.copytree(edition7.root, root)
    trajectory = edition7.robo.trajectories[3]
    path = root / "robo" / "trajectories" / f"{trajectory.file}.baselines"
    b = trajectory.baselines
    path.write_text(
        f"controller,deviation,controlcost\nlqr,{b.lqr_dev2 * 0.5!r},{b.lqr_ctrl2!r}\nzero,{b.zero_dev2!r},0.0\n"
    )
    write_manifest(root)
    stale = check_bundle(load_bundle(root), tracks=("robo",))
    assert len(stale.warnings) == 1
    assert stale.warnings[0].startswith(
        "robo: the lqr baselines are not what the oracle (SPEC.md 2.11) gives on 1 trajectories "
        f"(repetitions {trajectory.repetition}); e.g. {trajectory.file}: deviation^2"
    )
