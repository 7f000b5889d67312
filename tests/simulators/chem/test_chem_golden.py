"""The reference solver's runs in ``golden/chem`` (ACCEPTANCE.md: Y_default and terms to 1e-9)."""

from __future__ import annotations

import csv
import json
from typing import Any

import numpy as np
import pytest
from chem_data import GOLDEN

from simulators.bundle import ChemTrack
from simulators.chem.loss import deviation_start_index, j_ctrl, j_dev
from simulators.chem.model import inflows, interval_forcing, interval_t_eval
from simulators.chem.reference import simulate_instance
from simulators.chem.scoring import simulate_y

TOL = 1e-9
RESULTS: list[dict[str, Any]] = [
    r for r in json.loads((GOLDEN / "golden_chem.json").read_text())["results"]
    if r["solver"] == "default"
]  # fmt: skip


def _columns(path: str) -> dict[str, np.ndarray]:
    with (GOLDEN / path).open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {name: np.array([float(r[name]) for r in rows]) for name in rows[0]}


def _case(track: ChemTrack, result: dict[str, Any]) -> tuple[int, np.ndarray]:
    row = next(i for i, inst in enumerate(track.instances) if inst.id == result["ID"])
    assert track.instances[row].system == result["system"]
    assert track.instances[row].repetition == 0
    controls = np.zeros((len(track.instances), 8))
    controls[row] = result["u"]
    return row, controls


@pytest.mark.parametrize("result", RESULTS, ids=lambda r: f"{r['system']}-{r['control_name']}")
def test_golden_run(chem_track: ChemTrack, result: dict[str, Any]) -> None:
    row, controls = _case(chem_track, result)
    inst = chem_track.instances[row]
    stem = f"{result['system']}_{result['control_name']}"
    fine = _columns(f"{stem}_Y_fine.csv")
    coarse = _columns(f"{stem}_state_coarse_default.csv")

    grid, y_fast = simulate_y(chem_track, controls, [row], "lockstep")
    t_eval = interval_t_eval(chem_track.timegrid, chem_track.fine_resolution)
    w = inflows(controls[[row]], chem_track.control_matrix, chem_track.control_clip)
    forcing = interval_forcing(w, t_eval.shape[0], chem_track.n_impulse_intervals)[0]
    state = simulate_instance(
        np.array(inst.x0), np.array(chem_track.systems[inst.sysid].rates), forcing, t_eval,
        rtol=chem_track.rtol, atol=chem_track.atol,
    )  # fmt: skip

    np.testing.assert_allclose(grid, fine["t"], rtol=1e-11, atol=0)
    assert np.abs(y_fast[0] - fine["Y_default"]).max() <= TOL
    assert np.array_equal(y_fast[0], state[0])
    species = ["Y", *(f"Z{i}" for i in range(1, 15))]
    golden_coarse = np.array([coarse[name] for name in species])
    assert np.abs(state[:, ::100] - golden_coarse).max() <= TOL

    i0 = deviation_start_index(grid)
    dev = j_dev(y_fast[0], inst.target, grid, i0)
    ctrl = j_ctrl(np.array(result["u"]), chem_track.control_clip)
    assert dev == pytest.approx(result["J_dev"], abs=TOL)
    assert ctrl == pytest.approx(result["J_ctrl"], abs=TOL)
    assert dev + ctrl == pytest.approx(result["J_total"], abs=TOL)
    assert state[0, -1] == pytest.approx(result["Y_final"], abs=TOL)
    assert state.min() == pytest.approx(result["min_species_value"], abs=TOL)


def test_extreme_control_cost_counts_the_raw_first_interval(chem_track: ChemTrack) -> None:
    """The extreme golden control has |u| > 10: J_ctrl must use the 2021 raw-first-interval quirk."""
    result = next(r for r in RESULTS if r["control_name"] == "extreme")
    u = np.array(result["u"])
    naive = np.sqrt(np.mean(np.clip(u, -10, 10) ** 2)) / 20
    assert abs(naive - result["J_ctrl"]) > 1e-3  # the quirk matters for this control
    assert j_ctrl(u, chem_track.control_clip) == pytest.approx(result["J_ctrl"], abs=TOL)
