"""``lbd competition``: the competitions a server hosts, on the database directly.

* ``add BUNDLE``: host the competition of a verified bundle beside the others (what
  ``POST /api/v1/competitions`` does, for operators at the server's shell). Idempotent for the
  same bundle; another bundle under a hosted name is refused.
* ``list``: every hosted competition with its bundle and phases.

Like ``lbd admin``, these honour ``LBD_DATABASE_URL`` / ``LBD_DATA_DIR`` and migrate first.
Exit codes: 0 done; 1 the bundle is refused (every problem printed) or the name is taken.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import click

if TYPE_CHECKING:
    from server.services.errors import ServiceError


@click.group()
def competition() -> None:
    """Add and list the competitions this server hosts (LBD_DATABASE_URL / LBD_DATA_DIR)."""


def _describe(comp: Any) -> dict[str, Any]:
    return {
        "id": comp.id,
        "slug": comp.slug,
        "title": comp.title,
        "bundle": comp.bundle_path,
        "checksum": comp.bundle_checksum,
        "phases": [
            {"id": p.id, "track": t.name, "name": p.name} for t in comp.tracks for p in t.phases
        ],
    }


def _refuse(exc: ServiceError, as_json: bool) -> NoReturn:
    """Report a refused addition (a ServiceError): one JSON object on stdout with --json, every
    problem on stderr, exit 1."""
    if as_json:
        click.echo(json.dumps({"error": {"code": exc.code, "detail": exc.detail, **exc.extra}}))
    for line in exc.extra.get("problems", [exc.detail]):
        click.echo(line, err=True)
    raise click.ClickException(f"{exc.code}: the competition is not added")


@competition.command("add")
@click.argument("bundle", type=click.Path(path_type=Path, file_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def add(bundle: Path, as_json: bool) -> None:
    """Host the competition of the bundle at BUNDLE (it must pass `lbd bundle verify`)."""
    from server.bootstrap import open_database
    from server.cli.startup import settings_or_refuse
    from server.services import competition_setup
    from server.services.audit import Actor
    from server.services.errors import ServiceError

    settings = settings_or_refuse("competition")
    try:
        loaded = competition_setup.verified_bundle(bundle.resolve())
    except ServiceError as exc:
        _refuse(exc, as_json)
    db = open_database(settings)
    try:
        with db.write() as session:
            comp, created = competition_setup.add_competition(
                session, loaded, Actor("cli:competition")
            )
            out = {**_describe(comp), "created": created}
    except ServiceError as exc:
        _refuse(exc, as_json)
    finally:
        db.dispose()
    if as_json:
        click.echo(json.dumps(out))
    else:
        verb = "added" if created else "already hosted"
        click.echo(f"{out['slug']}: {verb} ({len(out['phases'])} phases, bundle {out['bundle']})")


@competition.command("list")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON array.")
def list_competitions(as_json: bool) -> None:
    """Every competition this server hosts."""
    from sqlalchemy import select

    from server.bootstrap import open_database
    from server.cli.startup import settings_or_refuse
    from server.db.models import Competition

    db = open_database(settings_or_refuse("competition"))
    try:
        with db.read() as session:
            rows = [
                _describe(c) for c in session.scalars(select(Competition).order_by(Competition.id))
            ]
    finally:
        db.dispose()
    if as_json:
        click.echo(json.dumps(rows))
        return
    for row in rows:
        click.echo(f"{row['slug']}\t{row['title']}\t{len(row['phases'])} phases\t{row['bundle']}")
