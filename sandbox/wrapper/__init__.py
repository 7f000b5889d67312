"""Our controller-side wrapper for bare ``controller.py`` submissions (runs inside the sandbox)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["WRAPPER_SCRIPT"]

#: The wrapper script, mounted read-only into the container (or run directly by the local runner).
WRAPPER_SCRIPT = Path(__file__).resolve().parent / "lbd_wrapcontroller.py"
