"""A bundle's files: each read through the manifest (``MANIFEST.sha256``, ``sha256sum`` format)
and checked against it exactly once, and the error every broken bundle raises."""

from __future__ import annotations

import csv
import hashlib
import io
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from simulators.names import PHASES as PHASES
from simulators.names import TRACKS as TRACKS
from simulators.names import PhaseName as PhaseName

__all__ = [
    "MANIFEST_NAME",
    "BundleError",
    "BundleReader",
    "broken",
    "read_manifest",
    "sha256_file",
    "write_manifest",
]

MANIFEST_NAME = "MANIFEST.sha256"


class BundleError(ValueError):
    """The bundle directory is missing, incomplete, inconsistent or does not match its manifest."""


def broken(path: Path | str, message: str) -> BundleError:
    return BundleError(f"broken bundle: {path}: {message}")


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def write_manifest(root: Path) -> Path:
    """(Re)write ``MANIFEST.sha256`` for every regular file under ``root`` (used by maintainers)."""
    lines = []
    for path in sorted(p for p in root.rglob("*") if p.is_file() and p.name != MANIFEST_NAME):
        lines.append(f"{sha256_file(path)}  {path.relative_to(root).as_posix()}\n")
    target = root / MANIFEST_NAME
    target.write_text("".join(lines), encoding="utf-8")
    return target


@dataclass
class BundleReader:
    """Reads bundle files, checking each against the manifest exactly once."""

    root: Path
    manifest: Mapping[str, str]
    checked: set[str] = field(default_factory=set)

    def path(self, rel: str) -> Path:
        path = self.root / rel
        if not path.is_file():
            raise broken(path, "file is missing")
        if rel not in self.manifest:
            raise broken(path, f"file is not listed in {MANIFEST_NAME}")
        return path

    def data(self, rel: str) -> bytes:
        path = self.path(rel)
        raw = path.read_bytes()
        if rel not in self.checked:
            if hashlib.sha256(raw).hexdigest() != self.manifest[rel]:
                raise broken(
                    path, f"sha256 does not match {MANIFEST_NAME} (file changed or corrupt)"
                )
            self.checked.add(rel)
        return raw

    def text(self, rel: str) -> str:
        try:
            return self.data(rel).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise broken(self.root / rel, f"not UTF-8: {exc}") from None

    def json(self, rel: str) -> Any:
        try:
            return json.loads(self.text(rel))
        except json.JSONDecodeError as exc:
            raise broken(self.root / rel, f"invalid JSON: {exc}") from None

    def csv_rows(self, rel: str) -> list[dict[str, str]]:
        return list(csv.DictReader(io.StringIO(self.text(rel))))


def read_manifest(root: Path) -> dict[str, str]:
    path = root / MANIFEST_NAME
    if not path.is_file():
        raise broken(path, "manifest is missing (write it with `lbd bundle manifest DIR`)")
    manifest: dict[str, str] = {}
    for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        digest, sep, rel = line.partition("  ")
        if not sep or len(digest) != 64 or rel in manifest:
            raise broken(path, f"line {lineno}: expected '<sha256>  <relative path>'")
        manifest[rel] = digest
    return manifest
