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


def local_bundle_path(recorded: str, checksum: str, fallback: Path) -> Path:
    """Where this machine holds the competition's bundle.

    The database records the path on the machine that loaded the competition; a worker on
    another machine (another install location) finds the same bundle -- same checksum -- at its
    own configured bundle path (``LBD_BUNDLE_PATH``, default: the shipped lbd2021).
    """
    if Path(recorded).is_dir():
        return Path(recorded)
    try:
        if fallback.is_dir() and cached_bundle(str(fallback)).checksum == checksum:
            return fallback
    except Exception:  # not a bundle, or a broken one: report the recorded path
        return Path(recorded)
    return Path(recorded)
