"""``lbd admin create-user``: works on the database directly and prints only the new token."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from server.cli.main import cli
from server.db.engine import Database
from server.services import accounts


@pytest.fixture
def env(database_url: str, tmp_path: Path) -> dict[str, str]:
    return {"LBD_DATABASE_URL": database_url, "LBD_DATA_DIR": str(tmp_path / "data")}


def test_create_user_prints_only_a_working_token(env: dict[str, str], database_url: str) -> None:
    runner = CliRunner()
    result = runner.invoke(
        cli, ["admin", "create-user", "ada", "--team", "Lovelace"], env=env, catch_exceptions=False
    )
    assert result.exit_code == 0, result.output
    assert result.stdout.count("\n") == 1
    token = result.stdout.strip()
    assert token.startswith("lbd_")
    db = Database(database_url)
    with db.read() as session:
        user = accounts.authenticate(session, token)
        assert user is not None
        assert (user.name, user.role.value, user.team.name if user.team else None) == (
            "ada",
            "participant",
            "Lovelace",
        )
    db.dispose()


def test_json_and_errors(env: dict[str, str]) -> None:
    runner = CliRunner()
    out = runner.invoke(
        cli, ["admin", "create-user", "boss", "--role", "organizer", "--json"], env=env
    )
    assert out.exit_code == 0, out.output
    body = json.loads(out.stdout)
    assert (body["name"], body["role"], body["team"]) == ("boss", "organizer", None)
    assert body["token"].startswith("lbd_")
    again = runner.invoke(cli, ["admin", "create-user", "boss", "--role", "organizer"], env=env)
    assert again.exit_code == 1
    assert "user_exists" in again.output
    no_team = runner.invoke(cli, ["admin", "create-user", "solo"], env=env)
    assert no_team.exit_code == 1
    assert "team_required" in no_team.output
    as_json = runner.invoke(cli, ["admin", "create-user", "boss", "--json"], env=env)
    assert as_json.exit_code == 1
    [line] = as_json.stdout.splitlines()  # one JSON object on stdout, the message on stderr
    assert json.loads(line)["error"]["code"] == "user_exists"
    assert "user_exists" in as_json.stderr


def test_a_refused_setting_is_a_usage_error_naming_the_variable(env: dict[str, str]) -> None:
    result = CliRunner().invoke(
        cli, ["admin", "create-user", "eve"], env={**env, "LBD_ROBO_PIDS": "0"}
    )
    assert result.exit_code == 2
    assert "LBD_ROBO_PIDS='0'" in result.stderr
    assert result.stdout == ""  # no token: nothing was created


def test_deactivate_and_activate_a_user_by_name(env: dict[str, str], database_url: str) -> None:
    from sqlalchemy import select

    from server.db.base import utcnow
    from server.db.models import ApiToken, AuditEvent, User, WebSession
    from server.services import sessions

    runner = CliRunner()
    made = runner.invoke(cli, ["admin", "create-user", "mallory", "--team", "M", "--json"], env=env)
    assert made.exit_code == 0, made.output
    token = json.loads(made.stdout)["token"]
    db = Database(database_url)
    try:
        with db.write() as session:
            opened = sessions.open_session(session, token, utcnow())
            assert isinstance(opened, sessions.Opened)
        out = runner.invoke(cli, ["admin", "deactivate-user", "mallory"], env=env)
        assert out.exit_code == 0, out.output
        assert out.stdout == "mallory deactivated: 1 token revoked, 1 browser session ended\n"
        with db.read() as session:
            assert accounts.authenticate(session, token) is None
            user = session.scalars(select(User).where(User.name == "mallory")).one()
            assert user.active is False
            assert session.scalars(select(ApiToken.revoked_at)).all()[-1] is not None
            assert session.scalars(select(WebSession.ended_why)).one() == "user_deactivated"
            [event] = session.scalars(
                select(AuditEvent).where(AuditEvent.action == "user.deactivated")
            ).all()
            assert (event.actor, event.subject) == ("cli:admin", f"user:{user.id}")
            assert event.details["tokens_revoked"] == 1
        again = runner.invoke(cli, ["admin", "deactivate-user", "mallory", "--json"], env=env)
        assert again.exit_code == 0, again.output
        assert json.loads(again.stdout) == {"id": user.id, "name": "mallory", "active": False}

        back = runner.invoke(cli, ["admin", "activate-user", "mallory"], env=env)
        assert back.exit_code == 0, back.output
        assert back.stdout.startswith("mallory is active again; their old tokens stay revoked")
        with db.read() as session:
            assert session.get(User, user.id).active is True  # type: ignore[union-attr]
            assert accounts.authenticate(session, token) is None  # old tokens stay revoked
            assert session.scalars(
                select(AuditEvent.action).where(AuditEvent.subject == f"user:{user.id}")
            ).all()[-2:] == ["user.deactivated", "user.activated"]
        assert runner.invoke(cli, ["admin", "activate-user", "mallory"], env=env).stdout == (
            "mallory is active\n"
        )
    finally:
        db.dispose()

    unknown = runner.invoke(cli, ["admin", "deactivate-user", "nobody", "--json"], env=env)
    assert unknown.exit_code == 1
    assert json.loads(unknown.stdout)["error"]["code"] == "user_not_found"
    assert "user_not_found" in unknown.stderr
