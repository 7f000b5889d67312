"""``lbd score chem``: output, JSON, exit codes (0 scored, 2 invalid, 1 internal failure)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from chem_data import AJOO, BUNDLE, TEMPLATE
from click.testing import CliRunner
from support.acceptance import AJOO_FINAL_PINNED

from server.cli import score_chem
from server.cli.main import cli
from server.cli.score import EXIT_INTERNAL, EXIT_INVALID, EXIT_SCORED
from simulators.chem.model import SimulationError

#: what the issue's JSON contract promises in every outcome
CONTRACT_KEYS = ("track", "phase", "score", "systems", "warnings", "verdict")


def _run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(cli, ["score", "chem", *args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result.exit_code, result.stdout, result.stderr


def test_human_output_prints_the_2021_score_and_the_table() -> None:
    code, out, err = _run(str(AJOO))
    assert code == EXIT_SCORED, err
    lines = out.splitlines()
    assert lines[0] == "CHEM final score: 0.0890"
    table = [line.split() for line in lines if line.startswith("system_")]
    assert [row[0] for row in table] == [f"system_{i:02d}" for i in range(2, 13, 2)]
    assert table[0] == ["system_02", "final", "0.1249", "0.0364", "0.0885"]  # ACCEPTANCE.md
    assert "warning" not in out


def test_json_output_full_precision() -> None:
    code, out, _ = _run(str(AJOO), "--json", "--phase", "final")
    assert code == EXIT_SCORED
    payload = json.loads(out)
    assert payload["track"] == "chem"
    assert payload["phase"] == "final"
    assert payload["verdict"] == "scored"
    assert payload["score"] == AJOO_FINAL_PINNED  # the pinned kernel's bits (support.acceptance)
    assert payload["score_printed"] == "0.0890"
    assert len(payload["systems"]) == 6
    assert {"score", "j_dev", "j_ctrl"} <= set(payload["systems"][0])
    assert payload["warnings"] == []
    assert len(payload["bundle"]["checksum"]) == 64


def test_warnings_are_reported_and_phase_all() -> None:
    code, out, _ = _run(str(TEMPLATE), "--phase", "all")
    assert code == EXIT_SCORED
    assert out.splitlines()[0] == "CHEM all score: 0.9569"
    assert sum(line.startswith("system_") for line in out.splitlines()) == 12
    assert "warning chem.empty_value: 4800 empty U value(s)" in out
    code, out, _ = _run(str(TEMPLATE), "--json", "--phase", "validation")
    payload = json.loads(out)
    assert payload["warnings"][0]["rule"] == "chem.empty_value"
    assert payload["warnings"][0]["count"] == 4800
    assert abs(payload["score"] - 0.945252) < 5e-7


def test_invalid_submission_exits_2_with_the_reason(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_bytes(AJOO.read_bytes().replace(b"!,", b",", 1))  # first ID loses its '!'
    code, out, err = _run(str(bad))
    assert code == EXIT_INVALID
    assert out == ""
    assert "chem.unknown_ids" in err
    assert "line 2" in err
    code, out, err = _run(str(bad), "--json")
    assert code == EXIT_INVALID
    payload = json.loads(out)
    assert payload["verdict"] == "invalid_submission"
    assert payload["score"] is None
    assert payload["error"]["rule"] == "chem.unknown_ids"
    assert payload["error"]["location"] == {"file": "bad.csv", "row": 2, "column": "ID"}
    assert "chem.unknown_ids" in err


def test_oversized_file_is_invalid_without_being_read(tmp_path: Path) -> None:
    huge = tmp_path / "huge.csv"
    with huge.open("wb") as fh:
        fh.truncate(10**12)  # sparse: the CLI must refuse it from its size
    code, out, err = _run(str(huge), "--json")
    assert code == EXIT_INVALID
    payload = json.loads(out)
    assert payload["verdict"] == "invalid_submission"
    assert payload["error"]["rule"] == "chem.too_large"
    assert payload["error"]["details"]["size"] == 10**12
    assert "chem.too_large" in err


def test_directory_submission_like_2021(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    shutil.copy(AJOO, tmp_path / "sub" / "submission.csv")
    code, out, _ = _run(str(tmp_path), "--json")
    assert code == EXIT_SCORED
    assert json.loads(out)["file"].endswith("submission.csv")
    (tmp_path / "empty").mkdir()
    code, out, _ = _run(str(tmp_path / "empty"), "--json")
    assert code == EXIT_INVALID
    assert json.loads(out)["error"]["rule"] == "chem.no_csv_file"


def test_broken_bundle_is_an_internal_failure(tmp_path: Path) -> None:
    broken = tmp_path / "bundle"  # the CHEM part of the bundle, one file edited
    shutil.copytree(BUNDLE / "chem", broken / "chem")
    shutil.copy(BUNDLE / "MANIFEST.sha256", broken)
    target = broken / "chem" / "test_instances.csv"
    target.chmod(0o644)
    target.write_text(target.read_text().replace("0.", "1.", 1))
    code, out, err = _run(str(AJOO), "--bundle", str(broken), "--json")
    assert code == EXIT_INTERNAL
    assert "sha256" in err
    payload = json.loads(out)
    assert payload["verdict"] == "platform_error"
    assert {k: payload[k] for k in CONTRACT_KEYS} == {
        "track": "chem",
        "phase": "final",
        "score": None,
        "systems": [],
        "warnings": [],
        "verdict": "platform_error",
    }


def test_solver_failure_is_reported_as_diverged(monkeypatch: pytest.MonkeyPatch) -> None:
    def failing(*args: object, **kwargs: object) -> None:
        raise SimulationError("required step size is less than spacing between numbers", 7, 2)

    monkeypatch.setattr(score_chem, "score_controls", failing)
    code, out, err = _run(str(AJOO), "--json")
    assert code == EXIT_INTERNAL
    payload = json.loads(out)
    assert payload["verdict"] == "simulation_diverged"
    assert set(CONTRACT_KEYS) <= set(payload)
    assert "instance 7, interval 2" in payload["error"]
    assert "simulation failed" in err


def test_unexpected_failure_is_internal_with_the_json_contract(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A bug anywhere (here in the parser) exits 1 with the traceback and a platform_error JSON."""

    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("parser bug")

    monkeypatch.setattr(score_chem, "parse_submission", broken)
    code, out, err = _run(str(AJOO), "--json")
    assert code == EXIT_INTERNAL
    assert "RuntimeError: parser bug" in err  # the traceback, for the bug report
    payload = json.loads(out)
    assert set(CONTRACT_KEYS) <= set(payload)
    assert (payload["verdict"], payload["score"]) == ("platform_error", None)
    assert "parser bug" in payload["error"]
