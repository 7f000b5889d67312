"""A content-addressed disk cache of rendered plots.

A result never changes once recorded (an evaluation writes it exactly once), so an image is fully
determined by (result id, plot kind, item, :data:`PLOT_VERSION`, format): that tuple's sha256 is the
file name. Writes go to a temporary file in the same directory and are renamed into place, so a
reader never sees half an image and two workers rendering the same plot at once both succeed.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path

from leaderboard.plots import PLOT_VERSION

__all__ = ["PlotCache", "plot_key"]


def plot_key(
    result_id: str, kind: str, fmt: str, item: str | None = None, version: str = PLOT_VERSION
) -> str:
    """Hex sha256 naming one rendered image."""
    fields = (str(result_id), kind, "" if item is None else item, version, fmt)
    return hashlib.sha256("\0".join(fields).encode("utf-8")).hexdigest()


class PlotCache:
    """Rendered images under ``root/<2 hex>/<sha256>.<fmt>``."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self._locks: dict[str, threading.Lock] = {}
        self._guard = threading.Lock()
        self.renders = 0  # images rendered by this process (the rest were cache hits)

    def path(self, key: str, fmt: str) -> Path:
        return self.root / key[:2] / f"{key}.{fmt}"

    def _lock(self, key: str) -> threading.Lock:
        with self._guard:
            return self._locks.setdefault(key, threading.Lock())

    def get_or_render(
        self,
        result_id: str,
        kind: str,
        fmt: str,
        render: Callable[[], bytes],
        item: str | None = None,
    ) -> Path:
        """The cached image's path, rendering it with ``render()`` first if it is not cached.

        Concurrent requests for the same image in this process render it once.
        """
        key = plot_key(result_id, kind, fmt, item)
        path = self.path(key, fmt)
        if path.is_file():
            return path
        with self._lock(key):
            if path.is_file():
                return path
            data = render()
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=f".{fmt}")
            try:
                with os.fdopen(fd, "wb") as fh:
                    fh.write(data)
                os.replace(tmp, path)
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise
            self.renders += 1
        with self._guard:
            self._locks.pop(key, None)
        return path
