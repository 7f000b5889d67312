"""Reading the hash-pinned locks (``requirements/*.txt``, ``sandbox/image/requirements-*.txt``)
and checking them against what they were generated from.

The format is what ``uv pip compile --generate-hashes`` writes: ``name==version \\`` followed by
``--hash=sha256:...`` continuation lines and ``# via`` comments.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version


@dataclass(frozen=True)
class Pin:
    name: str  # canonical
    version: str
    hashes: tuple[str, ...]


class LockFormatError(ValueError):
    pass


_ENTRY = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)")
_HASH = re.compile(r"--hash=sha256:([0-9a-f]{64})")


def parse_lock(text: str, source: str = "lock") -> dict[str, Pin]:
    """Pins by canonical name; every requirement line must be ``==``-pinned and hashed."""
    pins: dict[str, Pin] = {}
    # join backslash continuations into one logical line per requirement
    logical = re.sub(r"\\\n", " ", text)
    for number, line in enumerate(logical.splitlines(), 1):
        body = line.split(" #", 1)[0].strip()
        if not body or body.startswith("#"):
            continue
        match = _ENTRY.match(body)
        if match is None:
            raise LockFormatError(f"{source}: line {number} is not a `name==version` pin: {body!r}")
        hashes = tuple(_HASH.findall(body))
        if not hashes:
            raise LockFormatError(f"{source}: {match.group(1)} has no --hash=sha256")
        name = canonicalize_name(match.group(1))
        if name in pins:
            raise LockFormatError(f"{source}: {name} is pinned twice")
        pins[name] = Pin(name, match.group(2), hashes)
    return pins


def read_lock(path: Path) -> dict[str, Pin]:
    return parse_lock(path.read_text(), str(path))


def disagreements(requirements: Iterable[str], pins: Mapping[str, Pin]) -> list[str]:
    """How a lock fails the requirements it was generated from: a dependency missing, or a pin
    outside the requirement's range. Markers are evaluated for the running interpreter."""
    problems = []
    for text in requirements:
        req = Requirement(text)
        if req.marker is not None and not req.marker.evaluate({"extra": ""}):
            continue
        name = canonicalize_name(req.name)
        pin = pins.get(name)
        if pin is None:
            problems.append(f"{req.name}: required ({text}) but not in the lock")
        elif not req.specifier.contains(Version(pin.version), prereleases=True):
            problems.append(f"{req.name}: locked {pin.version}, outside {req.specifier}")
    return problems
