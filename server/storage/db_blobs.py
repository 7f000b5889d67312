"""Submission bytes kept in the database (table ``blobs``), written in the accept transaction.

A submission row and its bytes commit together, so no upload can be accepted without its bytes
and no orphan bytes are left by a failed accept. Workers read them from here on any machine and
keep a local file copy (:class:`server.storage.blobs.BlobStore`) as a cache.
"""

from __future__ import annotations

import functools
import hashlib
from typing import Any

from sqlalchemy import select
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from server.db.base import utcnow
from server.db.models import StoredBlob


def digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@functools.cache
def _insert(dialect: str) -> Any:
    insert = postgresql.insert if dialect == "postgresql" else sqlite.insert
    return insert(StoredBlob).on_conflict_do_nothing()


def store(session: Session, sha256: str, data: bytes) -> None:
    """Insert the bytes unless the same content is already stored (content addressing)."""
    statement = _insert(session.get_bind().dialect.name)
    session.connection().execute(
        statement, {"sha256": sha256, "size": len(data), "data": data, "created_at": utcnow()}
    )


def load(session: Session, sha256: str) -> bytes | None:
    """The stored bytes of ``sha256``, verified, or None when the database has none."""
    data = session.scalar(select(StoredBlob.data).where(StoredBlob.sha256 == sha256))
    if data is None:
        return None
    data = bytes(data)
    if digest(data) != sha256:
        raise OSError(f"blob {sha256} in the database is corrupt")
    return data
