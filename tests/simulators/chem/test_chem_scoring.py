"""The scoring API the server uses: ``score_controls`` and its result."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import numpy as np
import pytest

from simulators.bundle import ChemTrack
from simulators.chem import scoring
from simulators.chem.lockstep_rk45 import integrate_lockstep
from simulators.chem.scoring import ChemScore, score_controls


def test_keep_curves_gives_y_on_the_fine_grid(
    chem_track: ChemTrack, ajoo_controls: np.ndarray
) -> None:
    score = score_controls(chem_track, ajoo_controls, "final", keep_curves=True)
    assert score.fine_grid is not None
    assert score.curves is not None
    assert score.fine_grid.shape == (1901,)
    assert score.curves.shape == (300, 1901)
    assert not score.curves.flags.writeable
    first = score.instances[0]
    inst = chem_track.instance_by_id[first.id]
    assert score.curves[0, 0] == inst.x0[0]  # Y(0) is the hidden initial Y
    # the curve is what J_dev was computed from
    i0 = 1605
    dt = np.diff(score.fine_grid[i0:])
    dev = np.sqrt(
        np.sum(dt * (score.curves[0, i0:-1] - inst.target) ** 2)
        / (score.fine_grid[-1] - score.fine_grid[i0])
    )
    assert dev == pytest.approx(first.j_dev, rel=1e-14)
    assert score_controls(chem_track, ajoo_controls, "final").curves is None


def test_as_dict_is_json_and_complete(ajoo_scores: dict[str, ChemScore]) -> None:
    out = ajoo_scores["validation"].as_dict()
    text = json.dumps(out)
    back = json.loads(text)
    assert back["track"] == "chem"
    assert back["phase"] == "validation"
    assert back["score"] == ajoo_scores["validation"].score  # full precision survives JSON
    assert [s["name"] for s in back["systems"]] == [f"system_{i:02d}" for i in range(1, 12, 2)]
    assert len(back["instances"]) == 300
    assert set(back["instances"][0]) >= {"id", "j_dev", "j_ctrl"}
    assert "instances" not in ajoo_scores["validation"].as_dict(instances=False)


def test_bad_inputs_are_rejected(chem_track: ChemTrack) -> None:
    with pytest.raises(ValueError, match="shape"):
        score_controls(chem_track, np.zeros((599, 8)), "final")
    bad = np.zeros((600, 8))
    bad[3, 3] = np.inf
    with pytest.raises(ValueError, match="infinite"):
        score_controls(chem_track, bad, "final")
    with pytest.raises(ValueError, match="phase"):
        score_controls(chem_track, np.zeros((600, 8)), "leaderboard")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="method"):
        score_controls(chem_track, np.zeros((600, 8)), "final", method="euler")  # type: ignore[arg-type]


def test_only_the_phase_is_simulated(
    chem_track: ChemTrack, monkeypatch: pytest.MonkeyPatch
) -> None:
    simulated: list[int] = []

    def recording(*args: Any, **kwargs: Any) -> Any:
        simulated.append(args[1].shape[0])  # y0: one row per simulated instance
        return integrate_lockstep(*args, **kwargs)

    monkeypatch.setattr(scoring, "integrate_lockstep", recording)
    controls = np.zeros((600, 8))
    validation_rows = [
        i for i, inst in enumerate(chem_track.instances) if inst.phase == "validation"
    ]
    controls[validation_rows] = 7.0  # the other phase's controls do not matter
    final = score_controls(chem_track, controls, "final")
    assert simulated == [300]
    assert final == score_controls(chem_track, np.zeros((600, 8)), "final")
    assert {s.phase for s in final.systems} == {"final"}
    assert {i.phase for i in final.instances} == {"final"}


@pytest.mark.slow
def test_methods_agree_on_a_phase(chem_track: ChemTrack, ajoo_controls: np.ndarray) -> None:
    fast = score_controls(chem_track, ajoo_controls, "final", method="lockstep")
    slow = score_controls(chem_track, ajoo_controls, "final", method="solve_ivp")
    assert fast.score == slow.score
    assert fast.instances == slow.instances
    assert fast.systems == slow.systems


def test_scoring_does_not_import_scipy_integrate() -> None:
    """The lockstep path is self-contained: `lbd score chem` skips scipy.integrate's import cost."""
    code = (
        "import sys, simulators.chem.scoring, simulators.chem.submission, server.cli.score_chem; "
        "sys.exit('scipy.integrate' in sys.modules)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
