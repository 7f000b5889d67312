"""Who is asking: the one record of an authenticated user that the API, the pages and the
services share (read from a token or a browser session, detached from any database session)."""

from __future__ import annotations

from dataclasses import dataclass

from server.db.models import Role
from server.services.audit import Actor


@dataclass(frozen=True)
class Principal:
    """Who a token (or a browser session) belongs to, read in one query and detached from any
    session: what every authenticated request needs, the same object for the API and the pages."""

    user_id: int
    name: str
    role: Role
    team_id: int | None
    team: str | None

    @property
    def is_organizer(self) -> bool:
        return self.role is Role.ORGANIZER

    @property
    def actor(self) -> Actor:
        return Actor(label=f"user:{self.user_id}:{self.name}", user_id=self.user_id)
