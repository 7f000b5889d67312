"""Per-system and per-instance/trajectory results of a finished evaluation.

``ItemResult.series`` holds what the pages plot, compressed (``server.results.series``): the CHEM
Y(t) curve on the fine grid, or the realized ROBO path and controls.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import Double, ForeignKey, LargeBinary, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from server.db.base import Base


class SystemResult(Base):
    __tablename__ = "system_results"
    __table_args__ = (UniqueConstraint("evaluation_id", "system"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    evaluation_id: Mapped[int] = mapped_column(ForeignKey("evaluations.id", ondelete="CASCADE"))
    system: Mapped[str] = mapped_column(String(100))
    kind: Mapped[str | None] = mapped_column(String(32))
    score: Mapped[float | None] = mapped_column(Double)
    terms: Mapped[dict[str, Any]] = mapped_column(default=dict)


class ItemResult(Base):
    __tablename__ = "item_results"
    __table_args__ = (UniqueConstraint("evaluation_id", "item"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    evaluation_id: Mapped[int] = mapped_column(ForeignKey("evaluations.id", ondelete="CASCADE"))
    item: Mapped[str] = mapped_column(String(200))  # CHEM instance ID / ROBO trajectory key
    system: Mapped[str] = mapped_column(String(100))
    score: Mapped[float | None] = mapped_column(Double)
    terms: Mapped[dict[str, Any]] = mapped_column(default=dict)
    series: Mapped[bytes | None] = mapped_column(LargeBinary)
