"""Fixtures for the CHEM tests: the 2021 track, the real submissions, and scores computed once."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

# tests/ is on sys.path (tests/conftest.py), where tests/simulators/ (no __init__.py) would be taken
# for a namespace package ``simulators`` shadowing the real one; with the checkout on sys.path the
# regular package wins (same fix as tests/simulators/robo/conftest.py).
_REPO = str(Path(__file__).resolve().parents[3])
if _REPO not in sys.path:
    sys.path.append(_REPO)

from chem_data import AJOO, BUNDLE  # noqa: E402

from simulators.bundle import ChemTrack, load_bundle  # noqa: E402
from simulators.chem.scoring import ChemScore, score_controls  # noqa: E402
from simulators.chem.submission import parse_submission  # noqa: E402


@pytest.fixture(scope="session")
def chem_track() -> ChemTrack:
    return load_bundle(BUNDLE).chem


@pytest.fixture(scope="session")
def ajoo_controls(chem_track: ChemTrack) -> np.ndarray:
    return parse_submission(AJOO.read_bytes(), chem_track, filename=AJOO.name).controls


@pytest.fixture(scope="session")
def zero_controls(chem_track: ChemTrack) -> np.ndarray:
    return np.zeros((len(chem_track.instances), chem_track.control_dim))


@pytest.fixture(scope="session")
def ajoo_scores(chem_track: ChemTrack, ajoo_controls: np.ndarray) -> dict[str, ChemScore]:
    """Ajoo's scores for each phase, each computed on its own (lockstep)."""
    return {p: score_controls(chem_track, ajoo_controls, p) for p in ("final", "validation", "all")}


@pytest.fixture(scope="session")
def zero_scores(chem_track: ChemTrack, zero_controls: np.ndarray) -> dict[str, ChemScore]:
    return {p: score_controls(chem_track, zero_controls, p) for p in ("final", "validation", "all")}
