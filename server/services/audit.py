"""Append events to the audit log: who did what to which subject, with details.

An event is inserted at once, on the session's connection, in the session's transaction (one
prepared Core statement: the hot paths -- every upload, claim and result -- append one each).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy import insert
from sqlalchemy.orm import Session

from server.db.base import utcnow
from server.db.models import AuditEvent, User
from server.services.jsonsafe import json_safe


@dataclass(frozen=True)
class Actor:
    """Who acts: a user (``user:<id>``), a worker (``worker:<id>``) or the system itself."""

    label: str
    user_id: int | None = None

    @classmethod
    def of(cls, user: User) -> Actor:
        return cls(label=f"user:{user.id}:{user.name}", user_id=user.id)

    @classmethod
    def worker(cls, worker_id: str) -> Actor:
        return cls(label=f"worker:{worker_id}")


SYSTEM = Actor(label="system")


_INSERT = insert(AuditEvent)


def record(session: Session, actor: Actor, action: str, subject: str, **details: Any) -> None:
    session.connection().execute(
        _INSERT,
        {
            "at": utcnow(),
            "actor": actor.label,
            "actor_user_id": actor.user_id,
            "action": action,
            "subject": subject,
            "details": json_safe(details),
        },
    )
