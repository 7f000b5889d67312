"""The organizer's views: queue and workers, audit log, quota grants."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, Field

from server.api.params import NO_NUL


class WorkerOut(BaseModel):
    id: str
    host: str
    pid: int
    started_at: datetime
    heartbeat_at: datetime
    heartbeat_age_s: float
    alive: bool
    stopped_at: datetime | None
    capabilities: dict[str, Any]
    current_evaluation_id: int | None
    evaluations_done: int


class RunningOut(BaseModel):
    evaluation_id: int
    submission_id: int
    track: str
    phase_id: int
    worker: str | None
    progress_done: int
    progress_total: int
    started_at: datetime | None
    lease_expires_at: datetime | None


class QueueStatus(BaseModel):
    depth: int = Field(description="queued evaluations")
    by_state: dict[str, int]
    by_track: dict[str, dict[str, int]]
    oldest_queued_age_s: float | None
    running: list[RunningOut]
    workers: list[WorkerOut]
    robo_isolation: str = Field(description="how ROBO controllers are run by the live workers")


class AuditOut(BaseModel):
    id: int
    at: datetime
    actor: str
    action: str
    subject: str
    details: dict[str, Any]


class QuotaGrantIn(BaseModel):
    team: str = Field(pattern=NO_NUL)
    extra: int = Field(ge=1, le=100000)


class QuotaOut(BaseModel):
    phase_id: int
    team: str
    quota: int | None
    granted: int
    used: int
    remaining: int | None
