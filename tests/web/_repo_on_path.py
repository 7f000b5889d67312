"""Put the repository first on ``sys.path`` (imported for that effect by the page tests).

Under plain ``pytest`` the rootdir's ``tests/`` comes first on ``sys.path``, and ``tests/simulators``
and ``tests/leaderboard`` (directories without ``__init__.py``) then shadow the real packages as
namespace packages (``simulators.chem`` resolves to the test directory). With the repository
first, the real packages win; already imported namespace packages recompute their path.
"""

from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
if sys.path[0] != str(REPO):
    sys.path.insert(0, str(REPO))
