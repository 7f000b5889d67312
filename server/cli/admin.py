"""``lbd admin``: bootstrap operations that work on the database directly (no server needed)."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import click

if TYPE_CHECKING:
    from server.settings import Settings


@click.group()
def admin() -> None:
    """Administer the database directly (LBD_DATABASE_URL / LBD_DATA_DIR)."""


def _settings() -> Settings:
    """The server's settings, or exit 2 naming each refused ``LBD_*`` variable."""
    from server.cli.startup import settings_or_refuse

    return settings_or_refuse("admin")


@admin.command("create-user")
@click.argument("name")
@click.option(
    "--team", default=None, help="team of the user (created if new); participants need one"
)
@click.option(
    "--role",
    type=click.Choice(["participant", "organizer"]),
    default="participant",
    show_default=True,
)
@click.option("--json", "as_json", is_flag=True, help="print one JSON object instead of the token")
def create_user(name: str, team: str | None, role: str, as_json: bool) -> None:
    """Create a user and print ONLY its new API token (or, with --json, one JSON object)."""
    from server.bootstrap import open_database
    from server.db.models import Role
    from server.services import accounts
    from server.services.audit import Actor
    from server.services.errors import ServiceError

    db = open_database(_settings())
    try:
        with db.write() as session:
            user, token = accounts.create_user(session, name, Role(role), team, Actor("cli:admin"))
            out = {"id": user.id, "name": user.name, "role": role, "team": team, "token": token}
    except ServiceError as exc:
        if as_json:  # one JSON object on stdout, like the people-facing commands
            click.echo(json.dumps({"error": {"code": exc.code, "detail": exc.detail}}))
        raise click.ClickException(f"{exc.code}: {exc.detail}") from None
    finally:
        db.dispose()
    click.echo(json.dumps(out) if as_json else token)


def _set_active(name: str, active: bool, as_json: bool) -> None:
    """Deactivate or activate the user ``name`` directly in the database, like the API does."""
    from sqlalchemy import func, select

    from server.bootstrap import open_database
    from server.db.models import ApiToken, WebSession
    from server.services import accounts
    from server.services.audit import Actor
    from server.services.errors import ServiceError

    db = open_database(_settings())
    try:
        with db.write() as session:
            user = accounts.find_user(session, name)
            was_active = user.active
            tokens = (
                session.scalar(
                    select(func.count(ApiToken.id)).where(
                        ApiToken.user_id == user.id, ApiToken.revoked_at.is_(None)
                    )
                )
                or 0
            )
            opened = (
                session.scalar(
                    select(func.count(WebSession.id)).where(
                        WebSession.user_id == user.id, WebSession.ended_at.is_(None)
                    )
                )
                or 0
            )
            change = accounts.deactivate_user if not active else accounts.activate_user
            user = change(session, user.id, Actor("cli:admin"))
            out: dict[str, object] = {"id": user.id, "name": user.name, "active": user.active}
            if not active and was_active:
                out |= {"tokens_revoked": tokens, "sessions_ended": opened}
    except ServiceError as exc:
        if as_json:
            click.echo(json.dumps({"error": {"code": exc.code, "detail": exc.detail}}))
        raise click.ClickException(f"{exc.code}: {exc.detail}") from None
    finally:
        db.dispose()
    if as_json:
        click.echo(json.dumps(out))
    elif active and was_active:
        click.echo(f"{name} is active")
    elif active:
        click.echo(
            f"{name} is active again; their old tokens stay revoked: issue a new one "
            f"(POST /api/v1/users/{out['id']}/tokens)"
        )
    elif not was_active:
        click.echo(f"{name} was already deactivated")
    else:
        click.echo(
            f"{name} deactivated: {tokens} token{'' if tokens == 1 else 's'} revoked, "
            f"{opened} browser session{'' if opened == 1 else 's'} ended"
        )


@admin.command("deactivate-user")
@click.argument("name")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def deactivate_user(name: str, as_json: bool) -> None:
    """Deactivate a user: every token revoked, every browser session ended, no new token.

    Their submissions and results stay. Undo with activate-user (old tokens stay revoked).
    """
    _set_active(name, False, as_json)


@admin.command("activate-user")
@click.argument("name")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def activate_user(name: str, as_json: bool) -> None:
    """Let a deactivated user in again; their old tokens stay revoked (issue a new one)."""
    _set_active(name, True, as_json)


@admin.command("migrate")
def migrate_command() -> None:
    """Apply the database migrations (``lbd serve`` does this at start too)."""
    from server.bootstrap import open_database
    from server.db.migrate import current_revision

    db = open_database(_settings())
    click.echo(f"schema at revision {current_revision(db.engine)}")
    db.dispose()
