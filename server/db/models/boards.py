"""A generation counter per phase, bumped by every change that can alter one of its boards.

Leaderboards are cached by (phase, result set, viewer class) and tagged with the generation they
were computed at; a request compares the cached tag with this row (one primary-key read) and
recomputes on any difference, so a cached board is never stale. The bump happens inside the
transaction that makes the change, just before it commits (:mod:`server.boards.invalidation`).
"""

from __future__ import annotations

from sqlalchemy import BigInteger, ForeignKey
from sqlalchemy.orm import Mapped, mapped_column

from server.db.base import Base


class BoardGeneration(Base):
    __tablename__ = "board_generations"

    phase_id: Mapped[int] = mapped_column(
        ForeignKey("phases.id", ondelete="CASCADE"), primary_key=True
    )
    generation: Mapped[int] = mapped_column(BigInteger, default=0)
