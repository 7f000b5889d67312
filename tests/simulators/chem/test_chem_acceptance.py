"""Every CHEM figure of ACCEPTANCE.md, computed: phase scores, their terms, the per-system table.

The expected numbers are copied from ``bundles/lbd2021/ACCEPTANCE.md``; tolerances follow it: 1e-9
for the full-precision phase scores, half a unit of the last printed digit for printed figures.
Ajoo's final score is also checked to the last bit as the pinned BLAS kernel computes it.
"""

from __future__ import annotations

import numpy as np
import pytest
from chem_data import AJOO
from support.acceptance import AJOO_FINAL_ACCEPTANCE, AJOO_FINAL_PINNED, ZERO_FINAL_ACCEPTANCE

from simulators.bundle import ChemTrack
from simulators.chem.scoring import ChemScore, score_controls
from simulators.chem.submission import parse_submission

PHASE_TOL = 1e-9

# ACCEPTANCE.md, "CHEM": submission -> phase -> (score, decimals given; None = full precision)
PHASE_SCORES = {
    "ajoo": {
        "final": (AJOO_FINAL_ACCEPTANCE, None),
        "validation": (0.084143, 6),
        "all": (0.086575, 6),
    },
    "zero": {
        "final": (ZERO_FINAL_ACCEPTANCE, None),
        "validation": (0.945252, 6),
        "all": (0.956928, 6),
    },
}
# ACCEPTANCE.md, per-system table: system -> (phase, Ajoo score, Ajoo J_dev, Ajoo J_ctrl, zero score)
SYSTEMS = {
    "system_01": ("validation", 0.1303, 0.0353, 0.0949, 1.2561),
    "system_02": ("final", 0.1249, 0.0364, 0.0885, 1.1480),
    "system_03": ("validation", 0.1180, 0.0296, 0.0884, 1.2260),
    "system_04": ("final", 0.1370, 0.0419, 0.0951, 1.3414),
    "system_05": ("validation", 0.0622, 0.0269, 0.0353, 0.9597),
    "system_06": ("final", 0.0900, 0.0492, 0.0408, 1.0519),
    "system_07": ("validation", 0.0808, 0.0408, 0.0400, 1.0104),
    "system_08": ("final", 0.0667, 0.0316, 0.0351, 0.8716),
    "system_09": ("validation", 0.0695, 0.0304, 0.0391, 0.8267),
    "system_10": ("final", 0.0731, 0.0256, 0.0475, 0.9746),
    "system_11": ("validation", 0.0440, 0.0232, 0.0208, 0.3928),
    "system_12": ("final", 0.0424, 0.0203, 0.0221, 0.4240),
}


def _printed_tol(decimals: int | None) -> float:
    return PHASE_TOL if decimals is None else 0.5 * 10.0**-decimals + 1e-12


@pytest.mark.parametrize("phase", ["final", "validation", "all"])
@pytest.mark.parametrize("who", ["ajoo", "zero"])
def test_phase_scores(
    who: str, phase: str, ajoo_scores: dict[str, ChemScore], zero_scores: dict[str, ChemScore]
) -> None:
    score = (ajoo_scores if who == "ajoo" else zero_scores)[phase]
    expected, decimals = PHASE_SCORES[who][phase]
    assert abs(score.score - expected) <= _printed_tol(decimals)
    assert len(score.instances) == (600 if phase == "all" else 300)
    assert score.score == pytest.approx(score.j_dev_mean + score.j_ctrl_mean, abs=0)


def test_ajoo_final_prints_and_decomposes(ajoo_scores: dict[str, ChemScore]) -> None:
    final = ajoo_scores["final"]
    assert f"{final.score:.4f}" == "0.0890"
    assert abs(final.j_dev_mean - 0.034169) <= 5e-7
    assert abs(final.j_ctrl_mean - 0.054837) <= 5e-7
    # to the last bit under the pinned BLAS kernel (ACCEPTANCE.md's bits are the AVX-512 kernel's:
    # tests/support/acceptance.py, test_chem_numerics_pin.py)
    assert final.score == AJOO_FINAL_PINNED


def test_zero_final_prints(zero_scores: dict[str, ChemScore]) -> None:
    assert f"{zero_scores['final'].score:.4f}" == "0.9686"
    assert zero_scores["final"].j_ctrl_mean == 0.0


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_per_system_table(
    name: str, ajoo_scores: dict[str, ChemScore], zero_scores: dict[str, ChemScore]
) -> None:
    phase, score, dev, ctrl, zero = SYSTEMS[name]
    tol = _printed_tol(4)
    for scores in (ajoo_scores, zero_scores):
        in_phase = {s.name: s for s in scores[phase].systems}
        in_all = {s.name: s for s in scores["all"].systems}
        assert in_phase[name] == in_all[name], "a system's figures must not depend on the phase"
        assert name not in {
            s.name for s in scores["final" if phase == "validation" else "validation"].systems
        }
    a = {s.name: s for s in ajoo_scores["all"].systems}[name]
    z = {s.name: s for s in zero_scores["all"].systems}[name]
    assert (a.phase, a.n_instances) == (phase, 50)
    assert abs(a.score - score) <= tol
    assert abs(a.j_dev - dev) <= tol
    assert abs(a.j_ctrl - ctrl) <= tol
    assert abs(z.score - zero) <= tol


def test_phase_score_is_the_mean_of_its_instances(ajoo_scores: dict[str, ChemScore]) -> None:
    final = ajoo_scores["final"]
    assert {i.phase for i in final.instances} == {"final"}
    assert final.j_dev_mean == np.mean([i.j_dev for i in final.instances])
    assert final.j_ctrl_mean == np.mean([i.j_ctrl for i in final.instances])
    # the instances of a phase score the same when scored together with the other phase
    in_all = {i.id: i for i in ajoo_scores["all"].instances}
    assert all(in_all[i.id] == i for i in final.instances)


def _rewrite_u(data: bytes, values: np.ndarray, fmt: str) -> bytes:
    """The CSV with every U cell replaced by ``values`` (rows in file order) formatted by ``fmt``."""
    lines = data.decode().splitlines()
    header = lines[0].split(",")
    u_cols = [header.index(f"U{j}") for j in range(1, 9)]
    out = [lines[0]]
    for line, row in zip(lines[1:], values, strict=True):
        cells = line.split(",")
        for c, v in zip(u_cols, row, strict=True):
            cells[c] = format(v, fmt)
        out.append(",".join(cells))
    return ("\n".join(out) + "\n").encode()


def test_integer_valued_file_scores_like_the_float_file(
    chem_track: ChemTrack, ajoo_controls: np.ndarray
) -> None:
    """`0` instead of `0.0` (the 2021 evaluator crashed on an all-integer file) scores identically."""
    template = AJOO.read_bytes()
    rounded = np.round(ajoo_controls)  # integer-valued controls in instance order = file order
    as_int = parse_submission(_rewrite_u(template, rounded, ".0f"), chem_track)
    as_float = parse_submission(_rewrite_u(template, rounded, ".1f"), chem_track)
    assert b",0," in _rewrite_u(template, rounded, ".0f")
    assert np.array_equal(as_int.controls, as_float.controls)
    for phase in ("final", "validation"):
        a = score_controls(chem_track, as_int.controls, phase)
        b = score_controls(chem_track, as_float.controls, phase)
        assert a.score == b.score
        assert a.instances == b.instances
    zeros_int = np.zeros_like(rounded)
    z = parse_submission(_rewrite_u(template, zeros_int, ".0f"), chem_track)
    assert score_controls(chem_track, z.controls, "final").score == pytest.approx(
        0.9686040341278025, abs=PHASE_TOL
    )
