"""A generated edition served as the server's bundle: listed under its own name, uploads scored
against its own instances (the one-competition-per-server case; many per server is issue 14 item 3).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import accepted, make_settings, run_queue, submission
from fastapi.testclient import TestClient

from server.db.engine import Database
from server.settings import Settings
from simulators.bundle import default_bundle_path, load_bundle
from simulators.chem.scoring import score_controls
from simulators.editions.generate import EditionOptions, new_edition

TINY = EditionOptions(
    seed=9, chem_systems=2, robots=3, chem_instances=4, chem_training=1, robo_training=1,
    title="A generated edition",
)  # fmt: skip


@pytest.fixture(scope="module")
def edition(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("edition") / "e"
    return new_edition(out, load_bundle(default_bundle_path()), TINY).root


@pytest.fixture
def settings(database_url: str, tmp_path: Path, edition: Path) -> Settings:
    return make_settings(database_url, tmp_path / "data", bundle_path=edition)


def test_an_edition_is_listed_and_scores_uploads_against_its_own_instances(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    edition: Path,
) -> None:
    listed = client.get("/api/v1/competitions").json()
    assert [(c["slug"], c["title"]) for c in listed] == [("edition-9", "A generated edition")]
    chem = load_bundle(edition).chem
    lines = (edition / "chem" / "starter_kit" / "submission_template.csv").read_text().splitlines()
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    for row in rows:
        for i, name in enumerate(header):
            if name.startswith("U"):
                row[i] = "0.5"
    upload = "\n".join([lines[0], *(",".join(r) for r in rows)]).encode() + b"\n"
    token = make_user("ann", "team-a")
    sub = accepted(client, token, competition[("chem", "validation")], upload)
    assert [str(r) for r in run_queue(db, settings)] == ["recorded"]
    got = submission(client, token, sub["id"])
    assert (got["state"], got["verdict"]) == ("done", "scored")
    expected = score_controls(chem, np.full((len(chem.instances), 8), 0.5), "validation")
    assert got["score"] == expected.score
    assert got["provenance"]["bundle_checksum"] == load_bundle(edition).checksum
    assert [s["system"] for s in got["systems"]] == ["system_01"]
