"""Fixtures for the edition tests: small generated editions, made once per session."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

# tests/ is on sys.path (tests/conftest.py), where tests/simulators/ (no __init__.py) would be taken
# for a namespace package ``simulators`` shadowing the real one (see tests/simulators/robo/conftest.py).
_REPO = str(Path(__file__).resolve().parents[3])
if _REPO not in sys.path:
    sys.path.append(_REPO)
if getattr(sys.modules.get("simulators"), "__file__", "") is None:
    for _name in [n for n in sys.modules if n == "simulators" or n.startswith("simulators.")]:
        del sys.modules[_name]

from editions_data import small_edition  # noqa: E402

from simulators.bundle import Bundle  # noqa: E402


@pytest.fixture(scope="session")
def editions_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("editions")


@pytest.fixture(scope="session")
def edition7(editions_dir: Path) -> Bundle:
    """A small edition (2 CHEM systems, 3 robots), seed 7."""
    return small_edition(editions_dir / "seed7", 7)


@pytest.fixture(scope="session")
def edition7_again(editions_dir: Path) -> Bundle:
    """Seed 7 again, into another directory and with two processes building the robots."""
    return small_edition(editions_dir / "seed7-again", 7, jobs=2)


@pytest.fixture(scope="session")
def edition8(editions_dir: Path) -> Bundle:
    return small_edition(editions_dir / "seed8", 8)


@pytest.fixture(scope="session")
def hidden_edition(editions_dir: Path) -> Bundle:
    """Seed 11 with CHEM species Z9, Z13 and the ROBO joint velocities dX1, dY1 hidden."""
    return small_edition(
        editions_dir / "hidden", 11, hide_chem=("Z9", "Z13"), hide_robo=("dX1", "dY1")
    )
