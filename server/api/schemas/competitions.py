"""Competitions, tracks, phases and the public downloads."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import (
    AwareDatetime,
    BaseModel,
    Field,
    ValidationInfo,
    field_validator,
)

from server.api.params import NO_NUL, QUOTA_MAX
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


def _not_nullable(schema: dict[str, Any]) -> None:
    """Document a field that may be absent but not null: its schema without the null branch."""
    branches = [b for b in schema.pop("anyOf", []) if b.get("type") != "null"]
    if len(branches) == 1:
        schema.update(branches[0])
    elif branches:
        schema["anyOf"] = branches
    schema.pop("default", None)


def _absent_or(**field: Any) -> Any:
    return Field(default=None, json_schema_extra=_not_nullable, **field)


class PhaseUpdate(BaseModel):
    """Organizer changes to a phase; absent fields stay as they are.

    ``opens_at``, ``closes_at`` and ``quota`` may be null (no bound, unlimited); the other fields
    may be left out but not set to null. Times carry their offset (RFC 3339).
    """

    title: str | None = _absent_or(min_length=1, max_length=200, pattern=NO_NUL)
    opens_at: AwareDatetime | None = None
    closes_at: AwareDatetime | None = None
    visibility: Visibility | None = _absent_or()
    quota: int | None = Field(default=None, ge=0, le=QUOTA_MAX)
    unlimited_quota: bool = False
    counting_rule: Counting | None = _absent_or()
    budgets: dict[str, Any] | None = _absent_or()
    limits: dict[str, Any] | None = _absent_or()

    @field_validator("opens_at", "closes_at", "quota", mode="before")
    @classmethod
    def _json_type(cls, value: Any, info: ValidationInfo) -> Any:
        """The JSON type the document gives: a string for a time (not a number of seconds), an
        integer for the quota (``120`` or ``120.0``, as JSON Schema counts integers; not "5")."""
        if value is None:
            return value
        if info.field_name == "quota":
            if isinstance(value, float) and value.is_integer():
                return int(value)
            if type(value) is not int:
                raise ValueError("quota must be an integer")
        elif not isinstance(value, str):
            raise ValueError(f"{info.field_name} must be an RFC 3339 date-time string")
        return value

    @field_validator("title", "visibility", "counting_rule", "budgets", "limits")
    @classmethod
    def _given_means_not_null(cls, value: Any, info: ValidationInfo) -> Any:
        if value is None:
            raise ValueError(f"{info.field_name} may be left out, not set to null")
        return value


class TrackOut(BaseModel):
    name: str
    title: str
    phases: list[PhaseOut]


class CompetitionOut(BaseModel):
    slug: str
    title: str
    bundle_checksum: str
    tracks: list[TrackOut]


class CompetitionIn(BaseModel):
    """A competition to host: its bundle, a directory on the server (what ``lbd bundle new``
    wrote, or a copied bundle), read by the API and every worker at that path."""

    bundle: str = Field(
        min_length=1,
        max_length=1000,
        pattern=NO_NUL,
        description="absolute path of the bundle's directory on the server",
    )


class CompetitionSummary(BaseModel):
    slug: str
    title: str
    tracks: list[str]


class DownloadOut(BaseModel):
    name: str
    description: str
    size: int | None
    url: str
