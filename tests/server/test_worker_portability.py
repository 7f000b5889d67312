"""A worker needs only the database (and Redis, Docker): the submission's bytes come from the
database, and the competition's bundle is found by checksum at the worker's own bundle path
when the path recorded by the machine that loaded it does not exist here."""

from __future__ import annotations

from collections.abc import Callable

import pytest
from conftest import ChemFiles, accepted, run_queue, submission, upload
from fastapi.testclient import TestClient
from sqlalchemy import update

from server.db.engine import Database
from server.db.models import Competition
from server.settings import Settings

AJOO_VALIDATION = 0.0841433490361742


def test_a_worker_elsewhere_finds_the_bundle_by_checksum(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    token = make_user("ajoo", "Ajoo")
    with db.write() as session:  # the API machine installed the bundle somewhere else
        session.execute(update(Competition).values(bundle_path="/elsewhere/bundles/lbd2021"))
    sub = upload(client, token, competition[("chem", "validation")], chem_files.ajoo).json()
    assert [str(r) for r in run_queue(db, settings)] == ["recorded"]
    got = submission(client, token, sub["id"])
    assert got["verdict"] == "scored"
    assert got["score"] == pytest.approx(AJOO_VALIDATION, abs=1e-12)


def test_a_different_bundle_is_never_used(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    token = make_user("ajoo", "Ajoo")
    sub = accepted(client, token, competition[("chem", "validation")], chem_files.ajoo)
    with db.write() as session:  # recorded elsewhere, and not the bundle this worker has
        session.execute(
            update(Competition).values(bundle_path="/elsewhere/x", bundle_checksum="0" * 64)
        )
    run_queue(db, settings)
    got = submission(client, token, sub["id"])
    assert got["verdict"] == "platform_error"  # retried, then failed and refunded
    assert "bundle" in (got["message"] or "")
    assert got["charged"] is False
