"""ROBO controllers built for a test or a benchmark from the corpus's tracking controller.

``tests/corpus/robo/tracking`` is a model-based controller that tracks well; with a ``burn.json``
beside it, each answer after a trajectory's first also burns a chosen amount of CPU time first
(the answers do not change). :func:`burning_tracker` writes such a copy.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

CORPUS = Path(__file__).resolve().parent.parent / "corpus" / "robo"
TRACKING = CORPUS / "tracking"


def burning_tracker(directory: Path, cpu_ms: float) -> Path:
    """A copy of the tracking controller at ``directory`` that burns ``cpu_ms`` of CPU per step."""
    shutil.copytree(TRACKING, directory, ignore=shutil.ignore_patterns("__pycache__", "burn.json"))
    (directory / "burn.json").write_text(json.dumps({"cpu_ms": cpu_ms}))
    return directory
