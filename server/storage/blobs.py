"""Content-addressed files: ``<root>/<aa>/<bb>/<sha256>``, written atomically, never modified.

Since revision 0002 the submission bytes live in the database (:mod:`server.storage.db_blobs`);
this store is the worker's local cache of them (and still holds the bytes of submissions
accepted before 0002). The same bytes are stored once; content can only ever mean one thing, so
a cached file never needs invalidating, only verifying.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path


class BlobStore:
    def __init__(self, root: Path) -> None:
        self.root = root

    def path(self, sha256: str) -> Path:
        if len(sha256) != 64 or any(c not in "0123456789abcdef" for c in sha256):
            raise ValueError(f"not a sha256 hex digest: {sha256!r}")
        return self.root / sha256[:2] / sha256[2:4] / sha256

    def put(self, data: bytes, *, durable: bool = True) -> str:
        """Store ``data``; returns its sha256. ``durable=False`` skips the fsync (a cache)."""
        digest = hashlib.sha256(data).hexdigest()
        target = self.path(digest)
        if target.exists():
            return digest
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".tmp-")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                if durable:
                    os.fsync(fh.fileno())
            os.chmod(tmp, 0o444)
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return digest

    def read(self, sha256: str) -> bytes:
        data = self.path(sha256).read_bytes()
        if hashlib.sha256(data).hexdigest() != sha256:
            raise OSError(f"blob {sha256} is corrupt")
        return data

    def exists(self, sha256: str) -> bool:
        return self.path(sha256).is_file()

    def verified(self, sha256: str) -> bool:
        """True when the file is there and holds exactly the bytes of ``sha256``."""
        try:
            self.read(sha256)
        except OSError:
            return False
        return True
