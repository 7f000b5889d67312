"""Competitions, tracks, phases and the public downloads."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, Field

from server.db.models import Counting, Visibility


class PhaseOut(BaseModel):
    id: int
    competition: str
    track: str
    name: str
    title: str
    opens_at: datetime | None
    closes_at: datetime | None
    is_open: bool
    visibility: Visibility
    published: bool = Field(description="the official results are visible to participants")
    quota: int | None
    counting_rule: Counting
    budgets: dict[str, Any]
    limits: dict[str, Any]
    quota_used: int | None = Field(default=None, description="the viewer team's charged uploads")
    quota_remaining: int | None = None


class PhaseUpdate(BaseModel):
    """Organizer changes to a phase; absent fields stay as they are."""

    title: str | None = Field(default=None, min_length=1, max_length=200)
    opens_at: datetime | None = None
    closes_at: datetime | None = None
    visibility: Visibility | None = None
    quota: int | None = Field(default=None, ge=0)
    unlimited_quota: bool = False
    counting_rule: Counting | None = None
    budgets: dict[str, Any] | None = None
    limits: dict[str, Any] | None = None


class TrackOut(BaseModel):
    name: str
    title: str
    phases: list[PhaseOut]


class CompetitionOut(BaseModel):
    slug: str
    title: str
    bundle_checksum: str
    tracks: list[TrackOut]


class CompetitionSummary(BaseModel):
    slug: str
    title: str
    tracks: list[str]


class DownloadOut(BaseModel):
    name: str
    description: str
    size: int | None
    url: str
