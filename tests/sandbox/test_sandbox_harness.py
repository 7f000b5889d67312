"""The episode harness with the local runner: budgets, verdicts, progress, cancel, parallel jobs.

These run real controllers (the corpus's, under the worker's own Python) through the real wire
protocol and the real simulator; only ``DivergingEpisode`` stands in for a simulation that blows up.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from sandbox_testkit import CORPUS, BrokenEpisode, DivergingEpisode, DyingEpisode

from sandbox.budgets import Budgets
from sandbox.cores import CorePlan
from sandbox.evaluate import SERVER_CAPS, evaluate_robo
from sandbox.harness import split_blocks
from sandbox.runners import choose_runner
from sandbox.runners.base import ResourceLimits, RunnerError
from sandbox.runners.logs import TRUNCATION_NOTE, LogBuffer
from sandbox.verdicts import Verdict
from simulators.bundle import Bundle
from simulators.names import PhaseName
from tests.support.robo_episodes import run_policy

NO_CORES = CorePlan.from_setting("none")


def first(bundle: Bundle, n: int, phase: PhaseName = "validation") -> list[str]:
    return [t.file for t in bundle.robo.trajectories_for(phase)][:n]


# ---------------------------------------------------------------------------- budgets


def test_budget_defaults_come_from_the_bundle(bundle: Bundle) -> None:
    budgets = Budgets.from_track(bundle.robo)
    steps = bundle.robo.n_steps
    assert (budgets.first_answer_s, budgets.step_answer_s, budgets.per_trajectory_s) == (
        16.0,
        0.08,
        32.0,
    )
    assert budgets.total_for(240) == 32.0 * 240
    assert budgets.answer_deadline(0, steps) == 16.0
    assert budgets.answer_deadline(1, steps) == 0.08
    strict = budgets.replace(strict_2021=True)
    assert strict.answer_deadline(1, steps) == pytest.approx(1.1 * 0.08 * 199)
    assert strict.answer_deadline(199, steps) == pytest.approx(0.088)
    assert budgets.replace(single_request_max_s=10.0).answer_deadline(0, steps) == 10.0


@pytest.mark.parametrize(
    "change",
    [
        {"step_answer_s": 0.0},
        {"first_answer_s": -1.0},
        {"total_s": 0.0},
        {"max_consecutive_late": 0},
    ],
)
def test_nonsense_budgets_are_refused(change: dict[str, float]) -> None:
    with pytest.raises(ValueError, match=r"budget|max_consecutive_late"):
        Budgets(**change)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- plumbing


def test_log_buffer_keeps_the_tail_and_stops_at_the_read_cap() -> None:
    log = LogBuffer(tail_bytes=10, read_cap=100)
    assert log.feed(b"0123456789abcdef")
    assert log.tail() == TRUNCATION_NOTE + "6789abcdef"
    assert not log.feed(b"x" * 90)
    assert log.capped
    assert log.total_bytes == 106
    log.pump(iter([b"never read"]))
    assert log.total_bytes == 106


def test_blocks_are_contiguous_and_cover_everything(bundle: Bundle) -> None:
    items = list(bundle.robo.trajectories_for("final"))
    for jobs in (1, 2, 3, 7, 500):
        blocks = split_blocks(items, jobs)
        assert [t for block in blocks for t in block] == items
        assert max(map(len, blocks)) - min(map(len, blocks)) <= 1


# ---------------------------------------------------------------------------- verdicts and budgets


def local(bundle: Bundle, case: str, n: int = 2, **kwargs: object):  # type: ignore[no-untyped-def]
    return evaluate_robo(
        bundle, CORPUS / case, "validation", runner="local", jobs=kwargs.pop("jobs", 1),  # type: ignore[arg-type]
        trajectories=first(bundle, n), **kwargs,  # type: ignore[arg-type]
    )  # fmt: skip


def test_strict_2021_aborts_on_the_first_late_answer(bundle: Bundle) -> None:
    budgets = Budgets.from_track(bundle.robo, strict_2021=True, strict_step_factor=0.001)
    ev = local(bundle, "late_once", budgets=budgets)
    assert (ev.verdict, ev.reason) == (Verdict.TIMEOUT, "late_answer")
    assert ev.location is not None
    assert ev.location.step == 10


def test_trajectory_budget(bundle: Bundle) -> None:
    budgets = Budgets.from_track(bundle.robo, per_trajectory_s=0.6, max_consecutive_late=100)
    ev = local(bundle, "sleep_per_step", budgets=budgets)
    assert (ev.verdict, ev.reason) == (Verdict.TIMEOUT, "trajectory_budget")
    assert ev.location is not None
    assert ev.location.trajectory == first(bundle, 1)[0]


def test_total_budget(bundle: Bundle) -> None:
    budgets = Budgets.from_track(bundle.robo, total_s=0.5, max_consecutive_late=100)
    ev = local(bundle, "sleep_per_step", budgets=budgets)
    assert (ev.verdict, ev.reason) == (Verdict.TIMEOUT, "total_budget")
    assert ev.location is not None  # where the budget ran out
    assert ev.location.trajectory in first(bundle, 2)
    assert ev.location.step is not None
    assert ev.location.step >= 10
    assert f"step {ev.location.step}" in ev.message


def test_more_late_answers_allowed_in_a_row(bundle: Bundle) -> None:
    budgets = Budgets.from_track(bundle.robo, max_consecutive_late=8)
    ev = local(bundle, "busy_loop", budgets=budgets)
    assert (ev.verdict, ev.reason) == (Verdict.TIMEOUT, "too_many_late_answers")
    assert ev.location is not None
    assert ev.location.step == 3 + 8 - 1
    # the missed answers of the failing trajectory are the timeout's evidence, and are counted
    late = ev.provenance["failure_late_steps"]
    assert {x["step"] for x in late} >= set(range(3, 11))
    assert {x["trajectory"] for x in late} == {ev.location.trajectory}
    assert ev.late_steps == ev.provenance["late_steps"] >= 8


@pytest.mark.parametrize("jobs", [1, 2])
def test_simulation_diverged_is_its_own_verdict(bundle: Bundle, jobs: int) -> None:
    ev = local(bundle, "zero_bare", n=3, jobs=jobs, episode_factory=DivergingEpisode)
    assert (ev.verdict, ev.reason) == (Verdict.SIMULATION_DIVERGED, "simulation_diverged")
    assert ev.location is not None
    assert (ev.location.trajectory, ev.location.step) == (first(bundle, 1)[0], 3)


@pytest.mark.parametrize("jobs", [1, 2])
@pytest.mark.parametrize(
    ("factory", "rule"), [(BrokenEpisode, "internal_error"), (DyingEpisode, "worker_process_died")]
)
def test_a_platform_bug_is_a_platform_error_not_a_crash(
    bundle: Bundle, jobs: int, factory: type, rule: str
) -> None:
    """A bug in our code (an exception, or a harness process that dies) is the platform's."""
    ev = local(bundle, "zero_bare", n=2, jobs=jobs, episode_factory=factory)
    assert (ev.verdict, ev.reason) == (Verdict.PLATFORM_ERROR, rule)
    assert ev.verdict.is_platform_fault


def test_a_platform_bug_in_this_process_without_reserved_cores(bundle: Bundle) -> None:
    """Without reserved cores one job runs in the caller's process; a bug is still ours."""
    ev = local(bundle, "zero_bare", n=2, episode_factory=BrokenEpisode, cores=NO_CORES)
    assert (ev.verdict, ev.reason) == (Verdict.PLATFORM_ERROR, "internal_error")


def test_progress_and_cancel(bundle: Bundle) -> None:
    seen: list[tuple[int, int]] = []
    ev = local(bundle, "zero_bare", n=3, progress=lambda d, t: seen.append((d, t)))
    assert ev.verdict is Verdict.SCORED
    assert seen == [(1, 3), (2, 3), (3, 3)]
    ev = local(bundle, "zero_bare", n=3, should_stop=lambda: True)
    assert (ev.verdict, ev.reason) == (Verdict.PLATFORM_ERROR, "cancelled")


def test_invalid_submission_runs_nothing(bundle: Bundle, tmp_path) -> None:  # type: ignore[no-untyped-def]
    (tmp_path / "notes.txt").write_text("no controller here")
    ev = evaluate_robo(bundle, tmp_path, "final", runner="local")
    assert (ev.verdict, ev.reason) == (Verdict.INVALID_SUBMISSION, "no_entry_point")
    assert ev.runs == []
    assert ev.score is None


# ---------------------------------------------------------------------------- results


def test_replies_reach_the_simulator_unchanged(bundle: Bundle) -> None:
    """The tracking controller through the wire equals the same controller in-process with the
    same rounding, bit for bit: the harness adds nothing but transport."""
    import sys

    sys.path.insert(0, str(CORPUS / "tracking"))
    try:
        import controller as tracking  # the corpus controller, imported in this process
    finally:
        sys.path.pop(0)
    files = first(bundle, 2, "final")
    # A generous step budget: on a shared machine a descheduled step would (rightly) become zero
    # control and change the path; the 80 ms rule itself is tested with the corpus.
    budgets = Budgets.from_track(bundle.robo, step_answer_s=2.0)
    ev = evaluate_robo(
        bundle, CORPUS / "tracking", "final", runner="local", jobs=1, trajectories=files,
        budgets=budgets,
    )  # fmt: skip
    assert ev.verdict is Verdict.SCORED, ev.message
    assert ev.late_steps == 0
    track = bundle.robo
    for traj, result in zip((track.trajectories_for("final")[:2]), ev.trajectories, strict=True):
        system = track.system(traj.system)
        ctl = tracking.controller(system.name, system.control_dim)

        def policy(o, p, t, ctl=ctl):  # type: ignore[no-untyped-def]
            u = ctl.get_input(
                np.round(o, 6).reshape(-1, 1),
                np.round(p, 6).reshape(-1, 1),
                np.round(t, 6).reshape(-1, 1),
            )
            return np.round(np.asarray(u, dtype=np.float64).flatten(), 6)

        expected = run_policy(track, traj, policy)
        assert np.array_equal(result.positions, expected.positions)
        assert np.array_equal(result.controls, expected.controls)
        assert result.loss == expected.loss < 50


def test_evaluation_record(bundle: Bundle) -> None:
    ev = local(bundle, "zero_2021", n=2)
    assert ev.verdict is Verdict.SCORED
    record = ev.as_dict()
    for key in (
        "track",
        "phase",
        "score",
        "systems",
        "kinds",
        "warnings",
        "verdict",
        "controller_seconds",
        "provenance",
    ):
        assert key in record
    assert record["verdict"] == "scored"
    assert record["track"] == "robo"
    prov = record["provenance"]
    assert len(prov["submission_sha256"]) == 64
    assert prov["runner"]["runner"] == "local"
    assert prov["runner"]["isolated"] is False
    assert prov["budgets"]["first_answer_s"] == 16.0
    assert prov["limits"]["memory_bytes"] > 0
    assert [t["trajectory"] for t in prov["trajectory_timings"]] == first(bundle, 2)
    assert prov["late_steps"] == ev.late_steps
    assert any("does NOT isolate" in w for w in record["warnings"])
    assert all(run.step_s.shape == (200,) and (run.step_s > 0).all() for run in ev.runs)
    assert "positions" not in str(record["trajectories"])


# ---------------------------------------------------------------------------- runner choice, caps


def test_docker_is_forced_or_falls_back_loudly_without_an_engine(
    bundle: Bundle, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """--runner docker never degrades to the unisolated local runner; auto does, and says so."""
    monkeypatch.setenv("DOCKER_HOST", f"unix://{tmp_path}/no-engine.sock")
    with pytest.raises(RunnerError, match="no Docker engine answers"):
        choose_runner("docker", "current")
    ev = evaluate_robo(
        bundle, CORPUS / "zero_bare", "validation", runner="docker", trajectories=first(bundle, 1)
    )
    assert (ev.verdict, ev.reason) == (Verdict.PLATFORM_ERROR, "runner_unavailable")
    assert ev.runs == []
    auto = choose_runner("auto", "2021")
    assert (auto.config.name, auto.image) == ("local", None)
    assert "does NOT isolate" in auto.warnings[0]
    assert "no Docker engine answers" in auto.warnings[0]


def test_limits_are_capped_server_side_and_jobs_default_to_the_cpus(
    bundle: Bundle, tmp_path: Path
) -> None:
    (tmp_path / "notes.txt").write_text("nothing runs: the limits are decided before unpacking")
    asked = ResourceLimits(memory_bytes=1 << 40, pids=1 << 20, cpus=64.0, tmp_bytes=1 << 40)
    ev = evaluate_robo(bundle, tmp_path, "final", runner="local", limits=asked)
    limits = ev.provenance["limits"]
    assert (limits["memory_bytes"], limits["pids"], limits["cpus"], limits["tmp_bytes"]) == (
        SERVER_CAPS.memory_bytes,
        SERVER_CAPS.pids,
        SERVER_CAPS.cpus,
        SERVER_CAPS.tmp_bytes,
    )
    modest = evaluate_robo(bundle, tmp_path, "final", runner="local", limits=ResourceLimits(pids=7))
    assert modest.provenance["limits"]["pids"] == 7  # below the cap: kept
    assert ev.provenance["jobs"] == min(len(os.sched_getaffinity(0)), 240)
