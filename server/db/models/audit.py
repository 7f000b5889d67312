"""The append-only audit log: every organizer action and every evaluation state change.

Append-only is enforced by the database too: the migration installs triggers that reject UPDATE
and DELETE on this table (SQLite and PostgreSQL).
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import ForeignKey, String
from sqlalchemy.orm import Mapped, mapped_column

from server.db.base import Base, utcnow


class AuditEvent(Base):
    __tablename__ = "audit_events"

    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    actor: Mapped[str] = mapped_column(String(200))  # "user:3", "worker:host:pid", "system"
    actor_user_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"))
    action: Mapped[str] = mapped_column(String(64), index=True)
    subject: Mapped[str] = mapped_column(String(100))  # "submission:12", "phase:3", ...
    details: Mapped[dict[str, Any]] = mapped_column(default=dict)
