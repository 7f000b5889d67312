"""Accounts: users, teams, tokens."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, ConfigDict, Field

from server.api.params import NO_NUL
from server.db.models import Role

Name = Field(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9][A-Za-z0-9 ._@+-]*$")


class TeamIn(BaseModel):
    name: str = Name


class TeamOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    name: str
    created_at: datetime


class UserIn(BaseModel):
    name: str = Name
    role: Role = Role.PARTICIPANT
    team: str | None = Field(
        default=None, min_length=1, max_length=100, pattern=NO_NUL, description="created if new"
    )


class UserOut(BaseModel):
    id: int
    name: str
    role: Role
    team: str | None
    active: bool
    created_at: datetime


class TokenOut(BaseModel):
    id: int
    user_id: int
    prefix: str
    label: str
    created_at: datetime
    revoked_at: datetime | None


class NewToken(BaseModel):
    """A freshly issued token: ``token`` is shown this once and never again."""

    token: str
    info: TokenOut


class NewUser(BaseModel):
    user: UserOut
    token: str = Field(description="the user's first API token, shown once")


class TokenIn(BaseModel):
    label: str = Field(default="", max_length=100, pattern=NO_NUL)


class Profile(BaseModel):
    user: UserOut
    tokens: list[TokenOut]
