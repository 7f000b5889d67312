"""Workers as the database sees them: identity, what they can run, last heartbeat, current job."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import String
from sqlalchemy.orm import Mapped, mapped_column

from server.db.base import Base, utcnow


class WorkerRecord(Base):
    __tablename__ = "workers"

    id: Mapped[str] = mapped_column(String(200), primary_key=True)
    host: Mapped[str] = mapped_column(String(200))
    pid: Mapped[int]
    started_at: Mapped[datetime] = mapped_column(default=utcnow)
    heartbeat_at: Mapped[datetime] = mapped_column(default=utcnow)
    stopped_at: Mapped[datetime | None]
    capabilities: Mapped[dict[str, Any]] = mapped_column(default=dict)
    current_evaluation_id: Mapped[int | None]
    evaluations_done: Mapped[int] = mapped_column(default=0)
