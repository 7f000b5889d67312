"""Zips through the API: a CHEM zip made the way the 2021 notebook made it scores bit-identically to
its CSV; zip hazards are refused at upload for CHEM as for ROBO (4xx with the rule, no quota
used), including the ones that were a 500 (a corrupt LZMA controller.py) or accepted and then a
platform error (a name part over 255 bytes)."""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import AJOO, ChemFiles, accepted, run_queue, submission, upload
from fastapi.testclient import TestClient
from tests_server_helpers import PROBLEM, auth

from server.db.engine import Database
from server.settings import Settings

ZIP_CORPUS = Path(__file__).resolve().parents[1] / "corpus" / "zip"
CASES = {c["name"]: c for c in json.loads((ZIP_CORPUS / "cases.json").read_text())["cases"]}


def notebook_zip(csv: bytes) -> bytes:
    """``ZipFile('submission.zip', mode='w').write('submission.csv')``, as the 2021 notebook did."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, mode="w") as archive:
        archive.writestr("submission.csv", csv)  # the notebook's default: stored
    return buffer.getvalue()


def quota_used(client: TestClient, token: str, phase: int) -> int:
    used: int = client.get(f"/api/v1/phases/{phase}", headers=auth(token)).json()["quota_used"]
    return used


def test_a_chem_zip_scores_bit_identically_to_its_csv(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> None:
    phase = competition[("chem", "validation")]
    token = make_user("ajoo", "Ajoo")
    as_csv = accepted(client, token, phase, chem_files.ajoo, "submission.csv")
    as_zip = accepted(client, token, phase, notebook_zip(chem_files.ajoo), "submission.zip")
    assert as_zip["filename"] == "submission.zip"
    run_queue(db, settings)
    csv, zipped = submission(client, token, as_csv["id"]), submission(client, token, as_zip["id"])
    assert (csv["verdict"], zipped["verdict"]) == ("scored", "scored"), zipped["message"]
    assert zipped["score"] == csv["score"]  # the same bits
    assert [s["score"] for s in zipped["systems"]] == [s["score"] for s in csv["systems"]]
    assert zipped["sha256"] != csv["sha256"]  # the upload is kept as it was uploaded


def test_a_nested_chem_zip_with_clutter_is_scored_with_a_warning(
    client: TestClient,
    db: Database,
    settings: Settings,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
) -> None:
    phase = competition[("chem", "validation")]
    token = make_user("mac", "Mac users")
    data = (ZIP_CORPUS / "nested_with_clutter.zip").read_bytes()
    created = accepted(client, token, phase, data, "results.zip")
    assert any("README.txt" in w["message"] for w in created["upload_warnings"]), created
    run_queue(db, settings)
    got = submission(client, token, created["id"])
    assert got["verdict"] == "scored", got["message"]
    reference = accepted(client, token, phase, AJOO.read_bytes(), "ajoo.csv")
    run_queue(db, settings)
    assert got["score"] == submission(client, token, reference["id"])["score"]


@pytest.mark.parametrize(
    ("track", "case"),
    [
        ("robo", "corrupt_lzma_controller"),  # was a 500 at upload
        ("robo", "corrupt_bzip2"),  # was accepted, then a platform error in the worker
        ("robo", "long_name_bytes"),  # was accepted, then a platform error in the worker
        ("robo", "lying_size"),
        ("chem", "traversal"),
        ("chem", "bomb"),
        ("chem", "corrupt_lzma"),
        ("chem", "two_csvs"),
        ("chem", "no_csv"),
        ("chem", "symlink"),
    ],
)
def test_zip_hazards_are_refused_at_upload_with_their_rule(
    client: TestClient,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    track: str,
    case: str,
) -> None:
    phase = competition[(track, "validation")]
    token = make_user("mallory", "Mallory")
    refused = upload(client, token, phase, (ZIP_CORPUS / f"{case}.zip").read_bytes(), "s.zip")
    assert (refused.status_code, refused.headers["content-type"]) == (422, PROBLEM), refused.text
    assert refused.json()["code"] == CASES[case][track]
    assert quota_used(client, token, phase) == 0


def test_lbd_score_chem_scores_a_notebook_zip_like_its_csv(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from server.cli.main import cli

    csv = tmp_path / "submission.csv"
    csv.write_bytes(AJOO.read_bytes())
    zipped = tmp_path / "submission.zip"
    zipped.write_bytes(notebook_zip(AJOO.read_bytes()))
    runs = [
        CliRunner().invoke(cli, ["score", "chem", str(path), "--phase", "validation", "--json"])
        for path in (csv, zipped)
    ]
    assert [r.exit_code for r in runs] == [0, 0], runs[1].output
    plain, unwrapped = (json.loads(r.stdout) for r in runs)
    assert unwrapped["score"] == plain["score"]
    assert unwrapped["systems"] == plain["systems"]
    assert unwrapped["csv"] == "submission.csv"
    refused = CliRunner().invoke(cli, ["score", "chem", str(ZIP_CORPUS / "two_csvs.zip")])
    assert refused.exit_code == 2
    assert "chem.zip_several_csv" in refused.stderr
