"""Submission bytes in the database, content-addressed by sha256.

The database is the source of truth for uploads too: a worker on any machine that reaches the
database can evaluate any submission, without a file system shared with the API. Files under
``data_dir/blobs`` are only a local cache of these rows (see :mod:`server.storage.blobs`).
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import LargeBinary, String
from sqlalchemy.orm import Mapped, mapped_column

from server.db.base import Base, utcnow


class StoredBlob(Base):
    __tablename__ = "blobs"

    sha256: Mapped[str] = mapped_column(String(64), primary_key=True)
    size: Mapped[int]
    data: Mapped[bytes] = mapped_column(LargeBinary)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
