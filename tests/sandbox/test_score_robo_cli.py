"""``lbd score robo`` and ``lbd runner``: exit codes, messages and the JSON contract (fast paths).

The scored path over whole phases is in test_robo_acceptance.py (slow).
"""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner
from sandbox_testkit import CORPUS, zip_bytes

from server.cli.main import cli


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(cli, list(args), catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


def test_invalid_zip_exits_2_with_the_rule_on_stderr(tmp_path: Path) -> None:
    upload = tmp_path / "sub.zip"
    upload.write_bytes(zip_bytes({"controller.py": "x = 1\n", "../../etc/cron.d/x": "boom"}))
    code, out, err = run("score", "robo", str(upload), "--runner", "local")
    assert code == 2
    assert "invalid_submission" in err
    assert "path_traversal" in err
    assert out == ""


def test_invalid_submission_json(tmp_path: Path) -> None:
    upload = tmp_path / "sub.zip"
    upload.write_bytes(zip_bytes({"readme.md": "no controller"}))
    code, out, _err = run("score", "robo", str(upload), "--runner", "local", "--json")
    assert code == 2
    result = json.loads(out)
    assert (result["verdict"], result["reason"], result["score"]) == (
        "invalid_submission",
        "no_entry_point",
        None,
    )
    assert result["track"] == "robo"


def test_failing_controller_exits_2_with_where_and_its_log(tmp_path: Path) -> None:
    code, _out, err = run(
        "score", "robo", str(CORPUS / "crash_in_get_input"), "--runner", "local", "--jobs", "1"
    )
    assert code == 2
    assert "runtime_error" in err
    assert "step 3" in err
    assert "ValueError: participant bug" in err


def test_broken_bundle_exits_1(tmp_path: Path) -> None:
    code, out, err = run(
        "score", "robo", str(CORPUS / "zero_bare"), "--bundle", str(tmp_path), "--json"
    )
    assert code == 1
    assert json.loads(out)["verdict"] == "platform_error"
    assert "broken bundle" in err


def test_runner_build_reports_a_build_error(monkeypatch: object) -> None:
    import sandbox.image.build as build

    def fail(*args: object, **kwargs: object) -> None:
        raise build.BuildError("mmdebstrap is missing")

    monkeypatch.setattr("server.cli.runner.build_runner_image", fail)  # type: ignore[attr-defined]
    code, _out, err = run("runner", "build", "--profile", "2021")
    assert code == 1
    assert "mmdebstrap is missing" in err


def test_help_lists_the_options() -> None:
    code, out, _ = run("score", "robo", "--help")
    assert code == 0
    for option in ("--phase", "--runner", "--jobs", "--json", "--strict-2021"):
        assert option in out
