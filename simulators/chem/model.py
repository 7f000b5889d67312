"""The CHEM reaction network (SPEC.md 1.1-1.3): right-hand side, control inflow and time grids.

The state has 15 components in simulator order: index 0 is the response ``Y``, index i = 1..14 is
the hidden species ``Zi``. The ten mass-action reactions are data (:data:`REACTIONS`, the table of
SPEC.md 1.1); the right-hand side is derived from that table.

:func:`rhs` is written with elementwise numpy operations on the last axis only, so the same function
serves one instance (``x`` of shape ``(15,)``, the per-instance reference path) and many instances
at once (``x`` of shape ``(m, 15)``, the lockstep path) with bit-identical results per instance:
elementwise IEEE arithmetic does not depend on how many rows are computed together. Each species'
derivative sums its reaction terms in reaction order, then adds the control inflow, then applies
the non-negativity clamp of SPEC.md 1.1 (a derivative that would push a non-positive component
further down is set to 0; the state itself is never projected).
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "FloatArray",
    "IntArray",
    "SimulationError",
    "dynamic_controls",
    "fine_grid",
    "inflows",
    "interval_forcing",
    "interval_t_eval",
    "rhs",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

N_SPECIES: Final = 15
N_RATES: Final = 10
#: internal species names, index 0 = Y
SPECIES: Final = ("Y", *(f"Z{i}" for i in range(1, N_SPECIES)))

#: (rate index j for k_(j+1), reactants, products) in the order of SPEC.md 1.1; indices into SPECIES
REACTIONS: Final[tuple[tuple[int, tuple[int, ...], tuple[int, ...]], ...]] = (
    (0, (1, 2), (9,)),  # k1:  Z1 + Z2 -> Z9
    (1, (3, 4), (10,)),  # k2:  Z3 + Z4 -> Z10
    (2, (5, 6), (11,)),  # k3:  Z5 + Z6 -> Z11
    (3, (7, 8), (12,)),  # k4:  Z7 + Z8 -> Z12
    (4, (10,), (0,)),  # k5:  Z10 -> Y
    (5, (11,), (0,)),  # k6:  Z11 -> Y
    (6, (9, 0), (13,)),  # k7:  Z9 + Y -> Z13
    (7, (12, 0), (14,)),  # k8:  Z12 + Y -> Z14
    (8, (13,), (1, 2)),  # k9:  Z13 -> Z1 + Z2
    (9, (14,), (5, 6)),  # k10: Z14 -> Z5 + Z6
)
#: the control inflow w = B u enters d/dt of Z1..Z8 (internal indices 1..8)
N_INFLOW: Final = 8


def _index_tables() -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """Gather tables that turn the reaction list into a few vectorised numpy operations.

    Returns ``(first, bimolecular, second, terms)``: flux j is ``k_j * x[first[j]]``, times
    ``x[second[b]]`` for the bimolecular reactions ``bimolecular[b]``; ``terms`` is a
    ``(N_SPECIES, width)`` table of columns of the extended term vector ``[r, -r, w, 0]`` that are
    summed left to right into each species' derivative (padded with the zero column).
    """
    first = np.array([reactants[0] for _, reactants, _ in REACTIONS], dtype=np.intp)
    bimolecular = np.array([j for j, reactants, _ in REACTIONS if len(reactants) == 2], np.intp)
    second = np.array(
        [reactants[1] for _, reactants, _ in REACTIONS if len(reactants) == 2], np.intp
    )
    n = len(REACTIONS)
    inflow_col = 2 * n
    zero_col = inflow_col + N_INFLOW
    per_species: list[list[int]] = [[] for _ in range(N_SPECIES)]
    for j, reactants, products in REACTIONS:
        for species in reactants:
            per_species[species].append(n + j)  # consumed: -r_j
        for species in products:
            per_species[species].append(j)  # produced: +r_j
    for species_terms in per_species:
        species_terms.sort(key=lambda col: col % n)  # reaction order, as SPEC.md 1.1 writes them
    for i in range(N_INFLOW):
        per_species[1 + i].append(inflow_col + i)
    width = max(len(t) for t in per_species)
    terms = np.full((N_SPECIES, width), zero_col, dtype=np.intp)
    for species, species_terms in enumerate(per_species):
        terms[species, : len(species_terms)] = species_terms
    return first, bimolecular, second, terms


_FIRST, _BIMOLECULAR, _SECOND, _TERMS = _index_tables()
#: column-major view of the term table: _TERM_COLUMNS[c] are the c-th summands of all species
_TERM_COLUMNS: Final = tuple(np.ascontiguousarray(_TERMS[:, c]) for c in range(_TERMS.shape[1]))


def rhs(x: FloatArray, rates: FloatArray, inflow: FloatArray) -> FloatArray:
    """d/dt of the state ``x`` (``(..., 15)``) under rate constants ``(..., 10)`` and inflow ``(..., 8)``.

    Returns a new array; ``x`` is not modified. Leading axes broadcast (one instance or many).
    """
    r = rates * x[..., _FIRST]
    r[..., _BIMOLECULAR] *= x[..., _SECOND]
    zero = np.zeros((*r.shape[:-1], 1))
    extended = np.concatenate((r, -r, inflow, zero), axis=-1)
    d = extended[..., _TERM_COLUMNS[0]]
    for columns in _TERM_COLUMNS[1:]:
        d = d + extended[..., columns]
    d[(x <= 0.0) & (d < 0.0)] = 0.0
    return d


def dynamic_controls(u: FloatArray, clip: tuple[float, float]) -> FloatArray:
    """The control as it drives the dynamics: clipped to the box, NaN (missing) acting as 0."""
    return np.nan_to_num(np.clip(u, clip[0], clip[1]), nan=0.0)


def inflows(
    controls: FloatArray, control_matrix: FloatArray, clip: tuple[float, float]
) -> FloatArray:
    """The constant inflow ``w = B @ u`` of each instance during the impulse intervals, ``(n, 8)``.

    Computed one instance at a time with the matrix-vector product, the same way for every scorer.
    """
    u = dynamic_controls(np.asarray(controls, dtype=np.float64), clip)
    out = np.empty((u.shape[0], control_matrix.shape[0]))
    for i, row in enumerate(u):
        out[i] = np.dot(control_matrix, row)
    return out


def interval_forcing(inflow: FloatArray, n_intervals: int, n_impulse_intervals: int) -> FloatArray:
    """Per-interval inflow ``(n, n_intervals, 8)``: ``inflow`` on the impulse intervals, 0 after."""
    forcing = np.zeros((inflow.shape[0], n_intervals, inflow.shape[1]))
    forcing[:, :n_impulse_intervals] = inflow[:, None, :]
    return forcing


def interval_t_eval(timegrid: FloatArray, points_per_interval: int) -> FloatArray:
    """``t_eval`` of every coarse interval: ``(n_intervals, points + 1)`` equally spaced points.

    ``np.linspace`` returns both ends exactly, so consecutive intervals share their end points.
    """
    return np.array(
        [
            np.linspace(timegrid[k], timegrid[k + 1], points_per_interval + 1)
            for k in range(len(timegrid) - 1)
        ]
    )


def fine_grid(t_eval: FloatArray) -> FloatArray:
    """The fine grid: every interval's ``t_eval`` with the shared end points kept once (1901 points)."""
    return np.concatenate([t_eval[0], *(te[1:] for te in t_eval[1:])])


class SimulationError(RuntimeError):
    """The integrator could not advance an instance (step size underflow or non-finite state)."""

    def __init__(self, message: str, instance: int, interval: int) -> None:
        super().__init__(f"instance {instance}, interval {interval}: {message}")
        self.instance = instance
        self.interval = interval
