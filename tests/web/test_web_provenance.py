"""Provenance in words: what a recorded ROBO evaluation's provenance shows on its page (a record
shaped like the worker and the sandbox write it)."""

from __future__ import annotations

from datetime import UTC, datetime

from server.web import provenance_view

SHA = "789458395db66b6ac120062fb55edaed7e136b22de01410480fc9d604802944d"
RECORDED = {
    "submission_sha256": SHA,
    "submission": {
        "sha256": SHA,
        "filename": "tracking.zip",
        "layout": "bare",
        "root": "",
        "entry": "controller.py",
        "entry_args": [],
        "files": 2,
        "unpacked_bytes": 17325,
        "image_name": None,
        "profile": "current",
        "warnings": [],
    },
    "evaluator_version": "robo/lbd-eval-0.1.0",
    "bundle": "lbd2021",
    "bundle_checksum": "e248146a055b842e528351ebe41b9e9bbb457ac9de3133c1b53f0697a4e13c5b",
    "runner": {"runner": "docker", "isolated": True, "image": "lbd-runner:current", "image_digest": "sha256:8cf9"},
    "controller_exit": [{"exit_code": 137, "oom_killed": False, "signal": 9}],
    "controller_startup_seconds": [0.1666975420000],
    "trajectory_timings": [
        {"trajectory": f"t_{i:03d}.csv", "answer_seconds": 0.05, "answer_ms_p50": 0.2 + i / 1000, "answer_ms_max": 3.0 + i, "late_steps": []}
        for i in range(240)
    ],
    "late_steps": 7,
    "failure_late_steps": [],
    "started_at": 1797712239.8615577,
    "finished_at": 1797712270.0358784,
    "wall_seconds": 30.174321,
    "runner_warnings": [],
    "run_id": "bf0eee785cd2",
    "limits": {"memory_bytes": 1073741824, "pids": 128, "cpus": 1.0},
    "budgets": {"step_answer_s": 0.08, "first_answer_s": 16.0, "strict_2021": False},
    "timings": {"claimed_at": "2026-12-19T20:30:37.613347+00:00", "finished_at": "2026-12-19T20:31:10.383909+00:00", "seconds": 32.766126},
    "numerics": {"numpy": "2.4.6", "blas": [{"library": "libscipy_openblas64_"}]},
    "worker_id": "vm:embedded-0:1",
    "attempt": 1,
    "empty_thing": "",
    "containers_reaped_after_run": 0,
}  # fmt: skip


def render(verdict: str = "scored") -> tuple[dict[str, dict[str, str]], dict[str, str], str]:
    groups, rest = provenance_view.groups(
        RECORDED,
        submission_size=3281,
        evaluation_id=6,
        result_set_id=3,
        attempts=1,
        verdict=verdict,
        db_sha256=SHA,
    )
    shown = {g.title: {f.label: f.value for f in g.facts} for g in groups}
    notes = " ".join(f.note for g in groups for f in g.facts)
    return shown, {f.label: f.value for f in rest}, notes


def test_readable_groups_with_times_in_words_and_one_sha256() -> None:
    shown, rest, _ = render()
    assert list(shown) == [
        "Submission",
        "Evaluation",
        "Controller run",
        "Budgets",
        "Limits",
        "Numerics",
    ]
    everything = [v for g in shown.values() for v in g.values()] + list(rest.values())
    assert sum(SHA in v for v in everything) == 1  # the submission's sha256, once
    assert shown["Submission"]["Size"] == "3.2 KiB (3,281 bytes)"
    assert shown["Submission"]["Entry point"] == "controller.py"
    assert shown["Evaluation"]["Started"] == "2026-12-19 20:30 UTC"
    assert shown["Evaluation"]["Took"] == "33 s"
    assert shown["Evaluation"]["Attempt"] == "1 of 1"
    assert shown["Controller run"]["Run took"] == "30 s"
    assert shown["Limits"]["memory_bytes"] == "1 GiB"
    assert shown["Budgets"]["step_answer_s"] == "0.08 s"
    # the 240-entry timing blob is one line of figures; the plot has the per-step detail
    timing = shown["Controller run"]["Controller time"]
    assert timing.startswith("240 trajectories, 12 s waiting for answers; typical answer 0.32 ms")
    assert timing.endswith("slowest 242.0 ms; 7 late steps")
    assert all(len(v) < 400 for v in everything)
    # empty values are not listed; what is left is listed once
    assert "empty_thing" not in rest
    assert "runner_warnings" not in rest
    assert rest == {"containers_reaped_after_run": "0", "run_id": "bf0eee785cd2"}


def test_a_kill_at_the_end_of_a_scored_run_is_explained() -> None:
    shown, _, notes = render("scored")
    assert shown["Controller run"]["Controller exit"] == "exit 137, signal 9 (SIGKILL)"
    assert "we stopped the controller after its last trajectory" in notes
    _, _, failed = render("runtime_error")
    assert "after its last trajectory" not in failed


def test_an_out_of_memory_kill_is_named() -> None:
    fact = provenance_view.exit_fact(
        [{"exit_code": 137, "oom_killed": True, "signal": 9}], "memory_limit"
    )
    assert fact is not None
    assert "going over the memory limit" in fact.note


def test_recorded_moments_of_either_kind() -> None:
    assert provenance_view.moment(1797712239.86) == datetime(
        2026, 12, 19, 20, 30, 39, 860000, tzinfo=UTC
    )
    assert provenance_view.moment("2026-12-19T20:30:37+00:00") == datetime(
        2026, 12, 19, 20, 30, 37, tzinfo=UTC
    )
    assert provenance_view.moment(12) is None
    assert provenance_view.moment("soon") is None
