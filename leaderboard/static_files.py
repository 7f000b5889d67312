"""The pages' static assets (CSS, JS): read once, served with a content hash in their URL.

There is no build step: the files under ``leaderboard/static`` are served as they are. Only the
names listed here can be served, so a request path never reaches the file system.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cache
from pathlib import Path

__all__ = ["STATIC_DIR", "asset", "version"]

MEDIA_TYPES = {".css": "text/css; charset=utf-8", ".js": "text/javascript; charset=utf-8"}
NAMES = ("lbd.css", "lbd.js")
STATIC_DIR = Path(__file__).resolve().parent / "static"


@dataclass(frozen=True)
class Asset:
    name: str
    body: bytes
    media_type: str
    digest: str  # first 16 hex digits of sha256(body): the cache-busting version in URLs


@cache
def asset(name: str) -> Asset | None:
    """The asset called ``name``, or None for anything not in :data:`NAMES`."""
    if name not in NAMES:
        return None
    body = (STATIC_DIR / name).read_bytes()
    suffix = name[name.rfind(".") :]
    return Asset(name, body, MEDIA_TYPES[suffix], hashlib.sha256(body).hexdigest()[:16])


def version(name: str) -> str:
    found = asset(name)
    return found.digest if found else ""
