"""Bringing a deployment up: migrate the database, load the competition, make the first organizer.

Shared by ``lbd serve`` and ``lbd admin`` (and tests), so that every entry point sees the same
database state.
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from server.db import migrate
from server.db.engine import Database
from server.db.models import Competition, Role
from server.evaluation.bundles import cached_bundle
from server.services import accounts
from server.services.audit import SYSTEM
from server.services.competition_setup import ensure_competition
from server.settings import Settings

FIRST_ORGANIZER = "organizer"


def open_database(settings: Settings, *, upgrade: bool = True) -> Database:
    """The configured database, migrated to the current schema."""
    db = Database(settings.resolved_database_url())
    if upgrade:
        migrate.upgrade(db.engine)
    return db


def load_competition(db: Database, settings: Settings) -> Competition:
    bundle = cached_bundle(str(settings.resolved_bundle_path().resolve()))
    _ = bundle.image_policy  # read now: a broken robo/images.json stops the start, not an upload
    with db.write() as session:
        return ensure_competition(session, bundle)


def first_organizer(session: Session) -> str | None:
    """Create the first organizer if there is none; returns its token (the only time it is seen)."""
    if accounts.has_organizer(session):
        return None
    _, token = accounts.create_user(session, FIRST_ORGANIZER, Role.ORGANIZER, None, SYSTEM)
    return token
