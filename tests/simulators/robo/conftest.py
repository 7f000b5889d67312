"""Fixtures for the ROBO simulator tests: the 2021 track and the golden runs' summary."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest

# tests/conftest.py puts tests/ on sys.path, where tests/simulators/ (no __init__.py) is taken for a
# namespace package ``simulators`` shadowing the real one (the editable install's finder comes after
# the path finder). With the checkout on sys.path the regular package wins; if an earlier test
# module already imported the empty namespace package, it is dropped so the real one is imported.
# Remove this once pyproject.toml's pytest options carry ``pythonpath = ["."]``.
_REPO = str(Path(__file__).resolve().parents[3])
if _REPO not in sys.path:
    sys.path.append(_REPO)
if getattr(sys.modules.get("simulators"), "__file__", "") is None:
    for _name in [n for n in sys.modules if n == "simulators" or n.startswith("simulators.")]:
        del sys.modules[_name]

from robo_golden import GOLDEN_DIR  # noqa: E402

from simulators.bundle import RoboTrack, default_bundle_path, load_bundle  # noqa: E402


@pytest.fixture(scope="session")
def track() -> RoboTrack:
    return load_bundle(default_bundle_path()).robo


@pytest.fixture(scope="session")
def golden_summary() -> dict[tuple[str, str], dict[str, Any]]:
    """``_summary.json`` keyed by (system, sequence)."""
    rows = json.loads((GOLDEN_DIR / "_summary.json").read_text())
    return {(r["system"], r["sequence"]): r for r in rows}
