"""Per-system and per-instance/trajectory results of a finished evaluation, and its plots.

``ItemResult.series`` holds what the pages plot, compressed (``server.evaluation.series``): the
CHEM Y(t) curve on the fine grid and the submitted controls, or the realized ROBO path, controls
and answer times. ``PlotImage`` holds the images a submission page shows, rendered by the worker
when it recorded the result (``server.plots.stored``), so that no page view draws a figure.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import Double, ForeignKey, LargeBinary, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from server.db.base import Base, utcnow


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


class PlotImage(Base):
    """One rendered plot of an evaluation: ``kind`` and ``item`` as in its URL, ``fmt`` png/svg."""

    __tablename__ = "plot_images"
    __table_args__ = (UniqueConstraint("evaluation_id", "kind", "item", "fmt"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    evaluation_id: Mapped[int] = mapped_column(ForeignKey("evaluations.id", ondelete="CASCADE"))
    kind: Mapped[str] = mapped_column(String(32))
    item: Mapped[str] = mapped_column(String(200), default="")  # "" for a plot of every item
    fmt: Mapped[str] = mapped_column(String(8))
    version: Mapped[str] = mapped_column(String(16))  # leaderboard.plots.PLOT_VERSION
    data: Mapped[bytes] = mapped_column(LargeBinary)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
