"""Many competitions on one server (issue 14 item 3): a generated edition added beside lbd2021
through the API and through ``lbd competition add``, each listed, its uploads scored by its own
bundle, its boards separate; a broken bundle or a taken name is refused and nothing is loaded.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import ChemFiles, accepted, run_queue, submission
from fastapi.testclient import TestClient
from support.acceptance import AJOO_VALIDATION_PINNED
from tests_server_helpers import auth

from server.cli.main import cli
from server.db.engine import Database
from server.settings import Settings
from simulators.bundle import default_bundle_path, load_bundle, write_manifest
from simulators.chem.scoring import score_controls
from simulators.editions.generate import EditionOptions, new_edition

TINY = EditionOptions(
    seed=11, chem_systems=2, robots=3, chem_instances=4, chem_training=1, robo_training=1,
    title="Edition eleven",
)  # fmt: skip


@pytest.fixture(scope="module")
def edition(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("edition") / "e"
    return new_edition(out, load_bundle(default_bundle_path()), TINY).root


def _phases(body: dict[str, Any]) -> dict[tuple[str, str], int]:
    return {(t["name"], p["name"]): p["id"] for t in body["tracks"] for p in t["phases"]}


def _constant_upload(edition: Path, value: str) -> bytes:
    lines = (edition / "chem" / "starter_kit" / "submission_template.csv").read_text().splitlines()
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    for row in rows:
        for i, name in enumerate(header):
            if name.startswith("U"):
                row[i] = value
    return "\n".join([lines[0], *(",".join(r) for r in rows)]).encode() + b"\n"


def test_an_added_edition_is_hosted_beside_2021_with_its_own_scores_and_boards(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
    chem_files: ChemFiles,
    edition: Path,
) -> None:
    added = client.post(
        "/api/v1/competitions", json={"bundle": str(edition)}, headers=auth(organizer)
    )
    assert added.status_code == 201, added.text
    assert (added.json()["slug"], added.json()["title"]) == ("edition-11", "Edition eleven")
    new = _phases(added.json())
    assert set(new) == set(competition)
    assert not set(new.values()) & set(competition.values())

    listed = client.get("/api/v1/competitions").json()
    assert [c["slug"] for c in listed] == ["lbd2021", "edition-11"]

    again = client.post(
        "/api/v1/competitions", json={"bundle": str(edition)}, headers=auth(organizer)
    )
    assert again.status_code == 200, again.text
    assert _phases(again.json()) == new

    ann, bob = make_user("ann", "team-a"), make_user("bob", "team-b")
    old_sub = accepted(client, ann, competition[("chem", "validation")], chem_files.ajoo)
    new_sub = accepted(client, bob, new[("chem", "validation")], _constant_upload(edition, "0.5"))
    assert [str(r) for r in run_queue(db, settings)] == ["recorded", "recorded"]

    old_got = submission(client, ann, old_sub["id"])
    assert old_got["score"] == AJOO_VALIDATION_PINNED
    assert old_got["provenance"]["bundle_checksum"] == load_bundle(default_bundle_path()).checksum
    chem = load_bundle(edition).chem
    new_got = submission(client, bob, new_sub["id"])
    expected = score_controls(chem, np.full((len(chem.instances), 8), 0.5), "validation")
    assert new_got["score"] == expected.score
    assert new_got["provenance"]["bundle_checksum"] == load_bundle(edition).checksum

    old_board = client.get(f"/api/v1/phases/{competition[('chem', 'validation')]}/leaderboard")
    new_board = client.get(f"/api/v1/phases/{new[('chem', 'validation')]}/leaderboard")
    assert [r["team"] for r in old_board.json()["rows"]] == ["team-a"]
    assert [r["team"] for r in new_board.json()["rows"]] == ["team-b"]

    audit = client.get("/api/v1/admin/audit", headers=auth(organizer)).json()
    assert [e["action"] for e in audit].count("competition.added") == 1


def test_adding_a_competition_is_for_organizers_and_refuses_broken_bundles_whole(
    client: TestClient,
    organizer: str,
    make_user: Callable[..., str],
    edition: Path,
    tmp_path: Path,
) -> None:
    participant = make_user("carl", "team-c")
    denied = client.post(
        "/api/v1/competitions", json={"bundle": str(edition)}, headers=auth(participant)
    )
    assert denied.status_code == 403
    anonymous = client.post("/api/v1/competitions", json={"bundle": str(edition)})
    assert anonymous.status_code == 401

    relative = client.post(
        "/api/v1/competitions", json={"bundle": "bundles/x"}, headers=auth(organizer)
    )
    assert (relative.status_code, relative.json()["code"]) == (422, "bundle_invalid")

    broken = tmp_path / "broken"
    shutil.copytree(edition, broken)
    (broken / "chem" / "systems.json").write_text("{not json")
    refused = client.post(
        "/api/v1/competitions", json={"bundle": str(broken)}, headers=auth(organizer)
    )
    assert refused.status_code == 422, refused.text
    problem = refused.json()
    assert problem["code"] == "bundle_invalid"
    assert any(line.startswith("chem/systems.json") for line in problem["problems"]), problem

    # the same name with other data: a conflict, the hosted competition untouched
    other = tmp_path / "other"
    shutil.copytree(edition, other)
    spec = json.loads((other / "competition.json").read_text())
    spec["title"] = "Edition eleven, changed"
    (other / "competition.json").write_text(json.dumps(spec))
    write_manifest(other)
    assert (
        client.post(
            "/api/v1/competitions", json={"bundle": str(edition)}, headers=auth(organizer)
        ).status_code
        == 201
    )
    taken = client.post(
        "/api/v1/competitions", json={"bundle": str(other)}, headers=auth(organizer)
    )
    assert (taken.status_code, taken.json()["code"]) == (409, "competition_exists")
    hosted = client.get("/api/v1/competitions/edition-11").json()
    assert hosted["title"] == "Edition eleven"
    assert [c["slug"] for c in client.get("/api/v1/competitions").json()] == [
        "lbd2021",
        "edition-11",
    ]


def test_lbd_competition_add_hosts_a_bundle_on_the_database_directly(
    client: TestClient, settings: Settings, edition: Path, tmp_path: Path
) -> None:
    env = {
        "LBD_DATABASE_URL": settings.resolved_database_url(),
        "LBD_DATA_DIR": str(settings.data_dir),
    }
    runner = CliRunner()
    first = runner.invoke(cli, ["competition", "add", str(edition), "--json"], env=env)
    assert first.exit_code == 0, first.output
    out = json.loads(first.output)
    assert (out["slug"], out["created"]) == ("edition-11", True)
    assert len(out["phases"]) == 4
    second = runner.invoke(cli, ["competition", "add", str(edition), "--json"], env=env)
    assert second.exit_code == 0, second.output
    assert json.loads(second.output)["created"] is False

    listed = runner.invoke(cli, ["competition", "list", "--json"], env=env)
    assert [c["slug"] for c in json.loads(listed.output)] == ["lbd2021", "edition-11"]
    # the running server sees it: the database is the one truth
    assert [c["slug"] for c in client.get("/api/v1/competitions").json()] == [
        "lbd2021",
        "edition-11",
    ]

    missing = runner.invoke(cli, ["competition", "add", str(tmp_path / "nowhere")], env=env)
    assert missing.exit_code != 0


def test_the_pages_stay_whole_with_a_second_competition_hosted(
    client: TestClient,
    db: Database,
    settings: Settings,
    organizer: str,
    make_user: Callable[..., str],
    edition: Path,
) -> None:
    """The pages show the first competition (lbd2021); a second one hosted beside it, with a
    scored submission, breaks none of them, and its own submission's page is its own."""
    added = client.post(
        "/api/v1/competitions", json={"bundle": str(edition)}, headers=auth(organizer)
    )
    new = _phases(added.json())
    dora = make_user("dora", "team-d")
    sub = accepted(client, dora, new[("chem", "validation")], _constant_upload(edition, "0.5"))
    run_queue(db, settings)

    anonymous = [
        "/",
        "/c/lbd2021/tracks/chem/phases/validation",
        "/c/lbd2021/tracks/robo/phases/final",
    ]
    for path in anonymous:
        assert client.get(path).status_code == 200, path
    for token, paths in (
        (dora, ["/me", f"/submissions/{sub['id']}"]),
        (organizer, ["/organizer", f"/submissions/{sub['id']}", "/me"]),
    ):
        client.cookies.clear()
        assert client.post("/sign-in", data={"token": token}).status_code in (200, 303)
        for path in paths:
            page = client.get(path)
            assert page.status_code == 200, (path, page.text[:500])
    client.cookies.clear()
    assert client.post("/sign-in", data={"token": dora}).status_code in (200, 303)
    own = client.get(f"/submissions/{sub['id']}").text
    assert "team-d" in own
