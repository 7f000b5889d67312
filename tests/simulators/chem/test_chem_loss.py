"""The loss terms: the per-row (batched) forms equal the scalar definitions bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from simulators.bundle import ChemTrack
from simulators.chem.loss import (
    deviation_start_index,
    j_ctrl,
    j_ctrl_rows,
    j_dev,
    j_dev_rows,
)
from simulators.chem.scoring import simulate_y


@pytest.mark.parametrize("seed", [None, 11])
def test_rows_equal_scalar_definitions(
    chem_track: ChemTrack, ajoo_controls: np.ndarray, seed: int | None
) -> None:
    controls = ajoo_controls
    if seed is not None:  # large, clipped and missing controls
        rng = np.random.default_rng(seed)
        controls = rng.uniform(-30, 30, ajoo_controls.shape)
        controls[rng.random(controls.shape) < 0.2] = np.nan
    rows = list(range(0, 600, 5))
    grid, y = simulate_y(chem_track, controls, rows)
    i0 = deviation_start_index(grid)
    targets = np.array([chem_track.instances[i].target for i in rows])
    dev = j_dev_rows(y, targets, grid, i0)
    ctrl = j_ctrl_rows(controls[rows], chem_track.control_clip)
    for k, i in enumerate(rows):
        assert dev[k] == j_dev(y[k], targets[k], grid, i0)
        assert ctrl[k] == j_ctrl(controls[i], chem_track.control_clip)


def test_deviation_is_a_left_riemann_sum_from_the_point_nearest_40() -> None:
    grid = np.array([0.0, 10.0, 39.0, 40.5, 60.0, 80.0])
    y = np.array([9.0, 9.0, 9.0, 2.0, 4.0, 1000.0])  # the last value is never used
    i0 = deviation_start_index(grid)
    assert i0 == 3
    expected = np.sqrt(((60 - 40.5) * (2 - 1) ** 2 + (80 - 60) * (4 - 1) ** 2) / (80 - 40.5))
    assert j_dev(y, 1.0, grid, i0) == pytest.approx(expected, rel=1e-15)


def test_control_cost_counts_raw_values_once_and_missing_as_zero() -> None:
    clip = (-10.0, 10.0)
    u = np.array([3.0, -4.0, np.nan, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert j_ctrl(u, clip) == pytest.approx(np.sqrt(25 / 8) / 20, rel=1e-15)
    u = np.array([20.0, 0, 0, 0, 0, 0, 0, 0])
    assert j_ctrl(u, clip) == pytest.approx(np.sqrt((400 + 2 * 100) / 3 / 8) / 20, rel=1e-15)
