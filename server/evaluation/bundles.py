"""Bundles loaded once per process (a worker scores many submissions against the same data)."""

from __future__ import annotations

import functools
from pathlib import Path

from simulators.bundle import Bundle, load_bundle


@functools.lru_cache(maxsize=4)
def cached_bundle(path: str, checksum: str | None = None) -> Bundle:
    """The bundle at ``path``; with ``checksum``, fail unless it is that exact bundle."""
    bundle = load_bundle(Path(path))
    if checksum is not None and bundle.checksum != checksum:
        raise RuntimeError(
            f"bundle at {path} has checksum {bundle.checksum}, the competition expects {checksum}"
        )
    return bundle
