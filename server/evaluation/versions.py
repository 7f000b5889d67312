"""Evaluator versions: part of an evaluation's key, so a changed evaluator never overwrites scores.

The version names the track's scoring code: the package version plus, when the scoring module
declares one, its own ``EVALUATOR_VERSION`` (bumped by its owners when numbers may change).
"""

from __future__ import annotations

import functools
import importlib
from importlib.metadata import PackageNotFoundError, version

SCORING_MODULES = {"chem": "simulators.chem", "robo": "sandbox.evaluate"}


@functools.cache
def package_version() -> str:
    try:
        return version("lbd-eval")
    except PackageNotFoundError:
        return "0+unknown"


@functools.cache
def evaluator_version(track: str) -> str:
    if track not in SCORING_MODULES:
        raise ValueError(f"unknown track {track!r}")
    declared = None
    try:
        declared = getattr(
            importlib.import_module(SCORING_MODULES[track]), "EVALUATOR_VERSION", None
        )
    except ImportError:
        declared = None
    suffix = f"+{declared}" if declared else ""
    return f"{track}/lbd-eval-{package_version()}{suffix}"
