"""The Alembic migrations and the SQLAlchemy models describe the same schema, on both backends."""

from __future__ import annotations

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import text
from sqlalchemy.exc import DatabaseError

from server.db import migrate
from server.db.base import Base
from server.db.engine import Database
from server.services import audit
from server.services.audit import SYSTEM


def test_models_and_migrations_agree(db: Database) -> None:
    with db.engine.connect() as conn:
        context = MigrationContext.configure(conn, opts={"compare_type": True})
        differences = compare_metadata(context, Base.metadata)
    assert differences == []


def test_schema_is_at_head_and_downgrade_upgrade_round_trips(db: Database) -> None:
    assert migrate.current_revision(db.engine) == migrate.head_revision()
    migrate.downgrade(db.engine, "base")
    assert migrate.current_revision(db.engine) is None
    with db.engine.connect() as conn:
        tables = conn.dialect.get_table_names(conn)
    assert "evaluations" not in tables
    migrate.upgrade(db.engine)
    assert migrate.current_revision(db.engine) == migrate.head_revision()


def test_audit_log_is_append_only_in_the_database(db: Database) -> None:
    with db.write() as session:
        audit.record(session, SYSTEM, "test.event", "test:1", n=1)
    for statement in ("UPDATE audit_events SET action = 'x'", "DELETE FROM audit_events"):
        with pytest.raises(DatabaseError, match="append-only"), db.write() as session:
            session.execute(text(statement))
    with db.read() as session:
        assert session.execute(text("SELECT action FROM audit_events")).scalars().all() == [
            "test.event"
        ]


def test_upgrading_past_0004_revokes_the_old_cookie_tokens(db: Database) -> None:
    """Before 0004 a browser's cookie was an API token labelled ``web session``: the upgrade
    revokes those (a cookie must never work as a token), and leaves every other token alone."""
    migrate.downgrade(db.engine, "0003")
    with db.engine.begin() as conn:
        conn.execute(
            text(
                "INSERT INTO users (id, name, role, active, created_at) "
                "VALUES (1, 'ada', 'participant', true, CURRENT_TIMESTAMP)"
            )
        )
        for i, label in enumerate(["initial", "web session", "web session"], start=1):
            conn.execute(
                text(
                    "INSERT INTO api_tokens (id, user_id, token_hash, prefix, label, created_at) "
                    "VALUES (:id, 1, :hash, 'lbd_x', :label, CURRENT_TIMESTAMP)"
                ),
                {"id": i, "hash": f"{i:064d}", "label": label},
            )
    migrate.upgrade(db.engine)
    with db.engine.connect() as conn:
        rows = conn.execute(
            text("SELECT label, revoked_at IS NOT NULL FROM api_tokens ORDER BY id")
        ).all()
    assert [tuple(r) for r in rows] == [
        ("initial", False),
        ("web session", True),
        ("web session", True),
    ]
