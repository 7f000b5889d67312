"""The CHEM right-hand side, inflow and grids against SPEC.md 1.1-1.3 written out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from simulators.bundle import ChemTrack
from simulators.chem.loss import deviation_start_index
from simulators.chem.model import (
    dynamic_controls,
    fine_grid,
    inflows,
    interval_forcing,
    interval_t_eval,
    rhs,
)


def spec_rhs(x: np.ndarray, k: np.ndarray, w: np.ndarray) -> np.ndarray:
    """SPEC.md 1.1 transcribed literally (k1..k10 = k[0..9], Z_i = x[i], Y = x[0])."""
    Y, Z = x[0], x
    r1, r2, r3, r4 = k[0] * Z[1] * Z[2], k[1] * Z[3] * Z[4], k[2] * Z[5] * Z[6], k[3] * Z[7] * Z[8]
    r5, r6, r7, r8 = k[4] * Z[10], k[5] * Z[11], k[6] * Z[9] * Y, k[7] * Z[12] * Y
    r9, r10 = k[8] * Z[13], k[9] * Z[14]
    d = np.array(
        [
            r5 + r6 - r7 - r8,
            -r1 + r9 + w[0],
            -r1 + r9 + w[1],
            -r2 + w[2],
            -r2 + w[3],
            -r3 + r10 + w[4],
            -r3 + r10 + w[5],
            -r4 + w[6],
            -r4 + w[7],
            r1 - r7,
            r2 - r5,
            r3 - r6,
            r4 - r8,
            r7 - r9,
            r8 - r10,
        ]
    )
    d[(x <= 0) & (d < 0)] = 0.0
    return d


def test_rhs_is_the_spec_network(chem_track: ChemTrack) -> None:
    rng = np.random.default_rng(7)
    for system in chem_track.systems:
        k = np.array(system.rates)
        for _ in range(20):
            x = rng.uniform(-0.05, 1.5, 15)
            w = rng.uniform(-12, 12, 8)
            np.testing.assert_allclose(rhs(x, k, w), spec_rhs(x, k, w), rtol=1e-13, atol=1e-15)


def test_clamp_stops_only_non_positive_species_from_decreasing() -> None:
    k = np.full(10, 0.5)
    x = np.full(15, 0.3)
    x[3] = 0.0  # Z3 at zero, consumed by r2 and driven down by a negative inflow
    x[5] = -1e-4  # Z5 slightly negative, pushed up by a positive inflow: must not be clamped
    w = np.zeros(8)
    w[2] = -1.0
    w[4] = 2.0
    d = rhs(x, k, w)
    assert d[3] == 0.0
    assert d[5] == pytest.approx(spec_rhs(x, k, w)[5])
    assert d[5] > 0
    unclamped = x > 0
    np.testing.assert_allclose(d[unclamped], spec_rhs(x, k, w)[unclamped], rtol=1e-13)


def test_rhs_rows_are_independent_of_batch() -> None:
    """One row computed alone equals the same row computed among others, bit for bit."""
    rng = np.random.default_rng(3)
    x = rng.uniform(-0.01, 1, (50, 15))
    k = rng.uniform(0, 1, (50, 10))
    w = rng.uniform(-10, 10, (50, 8))
    batch = rhs(x, k, w)
    single = np.array([rhs(x[i], k[i], w[i]) for i in range(50)])
    assert np.array_equal(batch, single)
    before = x.copy()
    rhs(x, k, w)
    assert np.array_equal(x, before), "rhs must not modify its input"


def test_inflow_clips_and_treats_nan_as_zero(chem_track: ChemTrack) -> None:
    u = np.array([[12.0, -11.0, np.nan, 1.0, 4.0, -4.0, 0.0, 20.0]])
    w = inflows(u, chem_track.control_matrix, chem_track.control_clip)
    ud = np.array([10.0, -10.0, 0.0, 1.0, 4.0, -4.0, 0.0, 10.0])
    # SPEC.md 1.2: Z1 gets U1 + U5/4, Z2: U2 + U6/4, Z3: U1 + U7/4, Z4: U2 + U8/4, Z5: U3 + U7/4,
    # Z6: U4 + U8/4, Z7: U3 + U5/4, Z8: U4 + U6/4
    pairs = [(0, 4), (1, 5), (0, 6), (1, 7), (2, 6), (3, 7), (2, 4), (3, 5)]
    expected = [ud[a] + ud[b] / 4 for a, b in pairs]
    np.testing.assert_array_equal(w[0], expected)
    np.testing.assert_array_equal(dynamic_controls(u[0], (-10.0, 10.0)), ud)
    forcing = interval_forcing(w, 19, 3)
    assert forcing.shape == (1, 19, 8)
    assert np.array_equal(forcing[0, 2], w[0])
    assert not forcing[0, 3:].any()


def test_grids(chem_track: ChemTrack) -> None:
    t_eval = interval_t_eval(chem_track.timegrid, chem_track.fine_resolution)
    assert t_eval.shape == (19, 101)
    assert np.array_equal(t_eval[:, 0], chem_track.timegrid[:-1])
    assert np.array_equal(t_eval[:, -1], chem_track.timegrid[1:])
    k = np.arange(20)
    np.testing.assert_allclose(chem_track.timegrid, np.exp(k * np.log(81) / 19) - 1, rtol=1e-14)
    grid = fine_grid(t_eval)
    assert grid.shape == (1901,)
    assert (np.diff(grid) > 0).all()
    i0 = deviation_start_index(grid)
    assert i0 == 1605
    assert grid[i0] == 39.99769625696863  # SPEC.md 1.8
