"""``lbd score robo`` and ``lbd runner``: exit codes, messages and the JSON contract (fast paths).

The scored path over whole phases is in test_robo_acceptance.py (slow).
"""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner
from sandbox_testkit import CORPUS, zip_bytes

from server.cli.main import cli
from simulators.bundle import Bundle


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
    for option in ("--phase", "--runner", "--jobs", "--json", "--strict-2021", "--budget"):
        assert option in out


def test_strict_2021_aborts_at_the_first_late_answer(bundle: Bundle) -> None:
    """late_last_step is 0.3 s late at step 199 of the first trajectory: zero control for one
    step under our rules (see the corpus), an abort under the 2021 alarm of 1.1 * 80 ms there."""
    code, out, err = run(
        "score", "robo", str(CORPUS / "late_last_step"), "--runner", "local", "--jobs", "1",
        "--phase", "final", "--strict-2021", "--json",
    )  # fmt: skip
    assert code == 2, err
    result = json.loads(out)
    assert (result["verdict"], result["reason"]) == ("timeout", "late_answer")
    first = bundle.robo.trajectories_for("final")[0].file
    assert (result["location"]["trajectory"], result["location"]["step"]) == (first, 199)
    assert result["provenance"]["budgets"]["strict_2021"] is True
    assert "strict 2021 rules" in result["message"]
    assert "timeout" in err


def test_budget_overrides_reach_the_harness() -> None:
    """sleep_per_step sleeps 0.3 s from step 10 on: with 3 misses allowed in a row it ends at 12."""
    code, out, err = run(
        "score", "robo", str(CORPUS / "sleep_per_step"), "--runner", "local", "--jobs", "1",
        "--phase", "validation", "--budget", "max_consecutive_late=3",
        "--budget", "step_answer_s=0.05", "--json",
    )  # fmt: skip
    assert code == 2, err
    result = json.loads(out)
    assert (result["verdict"], result["reason"]) == ("timeout", "too_many_late_answers")
    assert result["location"]["step"] == 12
    budgets = result["provenance"]["budgets"]
    assert (budgets["max_consecutive_late"], budgets["step_answer_s"]) == (3, 0.05)
    assert "50 ms" in result["message"]


def test_a_bad_budget_override_is_a_usage_error_naming_it() -> None:
    for bad, says in (
        ("nope=1", "expected NAME=VALUE"),
        ("step_answer_s=-1", "step_answer_s must be a positive"),
        ("max_consecutive_late=many", "max_consecutive_late=many"),
        ("strict_2021=maybe", "expected true or false"),
    ):
        code, out, err = run(
            "score", "robo", str(CORPUS / "zero_bare"), "--runner", "local", "--budget", bad
        )
        assert code == 2, bad
        assert says in err, (bad, err)
        assert out == ""


def test_the_controllers_log_is_shown_not_obeyed(tmp_path: Path) -> None:
    """Clear screen, a forged green score line, a clipboard write, a rewritten line: shown as
    escapes (\\x1b, \\r), each controller line indented under the marker so none passes for ours."""
    controller = tmp_path / "controller.py"
    controller.write_bytes(
        (CORPUS / "terminal_escapes" / "controller.py")
        .read_bytes()
        .replace(b"return np.zeros(self.p)", b'raise RuntimeError("stops at the first step")')
    )
    code, _out, err = run(
        "score", "robo", str(controller), "--runner", "local", "--phase", "validation"
    )
    assert code == 2
    assert "runtime_error" in err
    assert "  | \\x1b[2J\\x1b[H\\x1b[1;32mROBO final score: 0.001\\x1b[0m" in err
    assert "  | \\x1b]52;c;cm0gLXJmIH4K\\x07" in err
    assert "  | real line\\rforged line" in err
    assert "  | RuntimeError: stops at the first step" in err
    for raw in ("\x00", "\x1b", "\x07", "\r", "\x9b", "\u202e"):
        assert raw not in err, repr(raw)
    assert not any(line.startswith("ROBO") for line in err.splitlines())


def test_cores_option_reaches_the_allocator_and_the_json(tmp_path: Path) -> None:
    """``--cores`` and ``--core-lock-dir`` (or LBD_RESERVED_CORES / LBD_CORE_LOCK_DIR): the job
    runs on the core given, its lock in the directory given; the JSON has the timing split.
    (A controller that crashes at step 3: the run is short.)"""
    import os

    cpu = max(os.sched_getaffinity(0))
    code, out, err = run(
        "score", "robo", str(CORPUS / "crash_in_get_input"), "--runner", "local",
        "--cores", str(cpu), "--core-lock-dir", str(tmp_path / "locks"), "--json",
    )  # fmt: skip
    assert code == 2, err
    result = json.loads(out)
    assert result["reason"] == "controller_exited"
    assert result["provenance"]["cores"]["reserved"] == [cpu]
    assert [j["core"] for j in result["provenance"]["job_cores"]] == [cpu]
    assert (tmp_path / "locks" / f"cpu{cpu}.lock").exists()
    assert result["late_steps"] == 0
    assert result["late_by_cause"] == {"cpu": 0, "wait": 0, "platform": 0}
    assert result["provenance"]["timing"]["rule"] == "own_time"
    code, _out, err = run("score", "robo", str(CORPUS / "zero_bare"), "--cores", "9999")
    assert code == 2
    assert "not among the online cpus" in err
