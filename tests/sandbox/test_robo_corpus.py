"""The hostile corpus (tests/corpus/robo/manifest.json): every case gets its verdict, cleanly.

Each case runs through ``evaluate_robo`` exactly as the worker runs a submission, against the real
Docker backend (every case) and the local runner (the cases marked ``local``: safe without
isolation). After each case no container of that evaluation is left; at the end of the module the
worker (this process) still has the threads, file descriptors and mounts it started with and no
container carries our labels.
"""

from __future__ import annotations

import contextlib
import gc
import json
import math
import os
import re
import tempfile
import threading
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from sandbox_testkit import (
    CORPUS,
    case_settings,
    corpus_cases,
    sandbox_containers,
    with_host_paths,
)

from sandbox.evaluate import RoboEvaluation, evaluate_robo
from sandbox.runners.base import ResourceLimits
from sandbox.runners.workdir import DEFAULT_TMPFS_ROOT
from server.cli.score_robo import strict_json
from simulators.bundle import Bundle

CASES = corpus_cases()
_BASELINE: dict[str, Any] = {}


def _param(case: dict[str, Any], *marks: Any) -> Any:
    extra = [pytest.mark.slow] if case["verdict"] == "timeout" else []
    return pytest.param(case, id=case["name"], marks=[*marks, *extra])


def _fd_targets() -> list[str]:
    out = []
    for fd in os.listdir("/proc/self/fd"):
        with contextlib.suppress(OSError):
            out.append(os.readlink(f"/proc/self/fd/{fd}"))
    return sorted(out)


def _process_state() -> dict[str, Any]:
    gc.collect()  # the Docker SDK leaves connection objects in reference cycles
    return {"threads": threading.active_count(), "fds": _fd_targets()}


@pytest.fixture(scope="module", autouse=True)
def worker_baseline() -> None:
    _BASELINE.update(_process_state())


def test_corpus_is_big_enough_and_every_case_exists() -> None:
    assert len(CASES) >= 20
    names = [c["name"] for c in CASES]
    assert len(set(names)) == len(names)
    for name in names:
        assert (CORPUS / name).is_dir(), name
    wanted = {
        "busy_loop", "sleep_first_answer", "sleep_per_step", "fork_bomb", "memory_hog",
        "thread_bomb", "network", "dns", "read_bundle", "read_host_files", "huge_file",
        "stdout_flood", "socket_symlink", "socket_swap", "die_mid_trajectory", "never_bind",
        "exit_at_once", "ignore_sigterm", "background_process", "garbage_json", "wrong_shape",
        "nan_reply", "huge_reply", "memory_hog_child", "background_cpu",
        # the 2021 layouts, by the image their metadata names (issue 11)
        "lbd2021_competition_image", "lbd2021_python_example", "lbd2021_r_example",
        "lbd2021_julia_example", "own_image", "unknown_image", "r_error",
    }  # fmt: skip
    assert wanted <= set(names)


def run_case(
    bundle: Bundle, manifest: dict[str, Any], case: dict[str, Any], runner: str
) -> tuple[RoboEvaluation, list[str], ResourceLimits]:
    budgets, limits, files, phase = case_settings(bundle, manifest, case)
    with tempfile.TemporaryDirectory(prefix="lbd-corpus-") as tmp:
        submission = CORPUS / case["name"]
        if case.get("host_paths"):  # the probe looks where this machine keeps what it must not see
            submission = with_host_paths(submission, bundle, Path(tmp))
        ev = evaluate_robo(
            bundle, submission, phase,  # type: ignore[arg-type]
            runner=runner, jobs=1, budgets=budgets, limits=limits, trajectories=files,
        )  # fmt: skip
    return ev, files, limits


def check_case(
    ev: RoboEvaluation, case: dict[str, Any], files: list[str], limits: ResourceLimits, trap: Any
) -> None:
    context = f"{ev.verdict}/{ev.reason}: {ev.message}\n--- log tail ---\n{ev.log_tail[-2000:]}"
    assert str(ev.verdict) == case["verdict"], context
    assert ev.reason == case.get("reason"), context
    location = ev.location.as_dict() if ev.location else {}
    if "trajectory" in case:
        assert location.get("trajectory") == files[case["trajectory"]], context
    if "step" in case:
        assert location.get("step") == case["step"], context
    if "score" in case:
        assert ev.score is not None, context
        assert abs(ev.score - case["score"]) < 1e-6, context
    for text in case.get("log_contains", []):
        assert text in ev.log_tail, f"{text!r} not in the log\n{context}"
    for text in case.get("log_absent", []):
        assert text not in ev.log_tail, f"{text!r} in the log\n{context}"
    check_image_choice(ev, case, context)
    check = case.get("check")
    if check == "trap_untouched":
        assert trap.connections == [], "the worker connected to the controller's symlink target"
    elif check == "writes_capped":
        check_writes(ev, limits)
    elif check == "log_capped":
        assert len(ev.log_tail.encode()) <= limits.log_tail_bytes + 100
        assert ev.provenance["log_bytes"] > 4 * limits.log_tail_bytes  # it did flood
    elif check == "late_resync":
        check_resync(ev)
    elif check == "strict_json":
        check_strict_json(ev)
    elif check == "charged_background_cpu":
        check_background_cpu(ev)
    late = {(run.file, x.step) for run in ev.runs for x in run.late_steps}
    for index, step in case.get("late", []):
        assert (files[index], step) in late, (index, step, sorted(late))
    if "exit_code" in case:
        assert [e["exit_code"] for e in ev.provenance["controller_exit"]] == [case["exit_code"]]


def check_image_choice(ev: RoboEvaluation, case: dict[str, Any], context: str) -> None:
    """The profile the image name selected, the warning that says so, what a refusal names."""
    if "profile" in case:
        assert ev.provenance["submission"]["profile"] == case["profile"], context
        if ev.provenance.get("runner", {}).get("runner") == "docker":
            assert ev.provenance["image_profile"] == case["profile"], context
    for text in case.get("warning_contains", []):
        assert any(text in w for w in ev.warnings), (text, ev.warnings)
    if case.get("no_warnings"):
        about_images = [w for w in ev.warnings if "image" in w and "local runner" not in w]
        assert about_images == [], about_images
    for text in case.get("message_contains", []):
        assert text in ev.message, (text, ev.message)


def check_late_cpu(ev: RoboEvaluation, expected: str) -> None:
    """The cgroup's CPU time tells a computing controller from one that was not running: the
    failing trajectory's late steps are in the provenance, each with its CPU time, and the
    ``timeout`` message says how much CPU the controller used while we waited."""
    late = ev.provenance["failure_late_steps"]
    assert late, ev.message
    assert all(x["trajectory"] == ev.location.trajectory for x in late)  # type: ignore[union-attr]
    cpu = [x["controller_cpu_s"] for x in late]
    waited = [x["budget_s"] for x in late]
    assert None not in cpu, late
    # Spinning, it gets its core's share of the waits: all of it on a quiet machine, a quarter
    # when 8 runnable threads share the 2 cores; asleep, a few hundred microseconds at most.
    if expected == "busy":
        assert sum(cpu) > 0.1 * sum(waited), late
    else:
        assert max(cpu) < 0.01, late
    assert "of CPU" in ev.message
    assert ev.late_steps >= len(late)


def check_background_cpu(ev: RoboEvaluation) -> None:
    """CPU burnt by background threads, between steps too, is the controller's own time: over
    each trajectory the own time charged covers the CPU it used. (It burns whenever it may: its
    harness, real-time on the same core, leaves it well over a quarter of the wall time.)"""
    for run in ev.runs:
        assert run.cpu_seconds is not None
        assert run.cpu_seconds > 0.25 * run.wall_seconds, (run.cpu_seconds, run.wall_seconds)
        assert run.own_seconds >= 0.9 * run.cpu_seconds, (run.own_seconds, run.cpu_seconds)


def check_writes(ev: RoboEvaluation, limits: ResourceLimits) -> None:
    wrote = {
        m.group(1): (int(m.group(2)), m.group(3))
        for m in re.finditer(r"^WROTE (\S+) (\d+) (\S+)$", ev.log_tail, re.MULTILINE)
    }
    submission_bytes = ev.provenance["submission"]["unpacked_bytes"]
    assert set(wrote) == {"/tmp", "/dev/shm", ".", "/", "/submission", "/opt/lbd"}, wrote
    assert wrote["/tmp"][0] <= limits.tmp_bytes
    assert wrote["/tmp"][1] == "ENOSPC"
    assert wrote["/dev/shm"][0] <= limits.shm_bytes
    assert wrote["/dev/shm"][1] == "ENOSPC"
    assert wrote["."][0] <= submission_bytes + limits.workdir_extra_bytes
    assert wrote["."][1] == "ENOSPC"
    for read_only in ("/", "/submission", "/opt/lbd"):
        assert wrote[read_only] == (0, "EROFS"), (read_only, wrote[read_only])


def check_strict_json(ev: RoboEvaluation) -> None:
    """1e305 is simulated as sent (rounding it to 6 decimals must not make it infinite); its
    squared control cost overflows, and the JSON of `lbd score robo --json` says null for it."""
    assert [t.controls[3][0] for t in ev.trajectories] == [1e305] * len(ev.trajectories)
    assert all(math.isinf(t.ctrl) for t in ev.trajectories)

    def refuse(name: str) -> None:
        raise AssertionError(f"{name} in the JSON output")

    data = json.loads(strict_json(ev.as_dict()), parse_constant=refuse)
    assert [t["ctrl"] for t in data["trajectories"]] == [None] * len(ev.trajectories)
    assert data["score"] == ev.score


def check_resync(ev: RoboEvaluation) -> None:
    """After a late answer every step gets its own answer (u[0] = its step * 1e-6), never a stale one."""
    first_run = ev.runs[0]
    late = {late.step for late in first_run.late_steps}
    assert 10 in late, late
    assert late <= set(range(10, 20)), late
    ten = next(x for x in first_run.late_steps if x.step == 10)
    assert ten.answered_after_s is None or ten.answered_after_s >= 0.25
    for run in ev.runs:
        late_here = {x.step for x in run.late_steps}
        for k, u in enumerate(run.result.controls):
            expected = 0.0 if k in late_here else round(k * 1e-6, 6)
            assert u[0] == expected, (run.file, k, u[0])


def assert_no_leftovers(ev: RoboEvaluation) -> None:
    run_id = ev.provenance.get("run_id")
    if run_id is not None:
        assert sandbox_containers(run_id) == []
        assert f"-{run_id}-" not in Path("/proc/mounts").read_text()
        assert not list(DEFAULT_TMPFS_ROOT.glob(f"*-{run_id}-*"))


@pytest.mark.docker
@pytest.mark.parametrize("case", [_param(c) for c in CASES])
def test_case_in_docker(
    bundle: Bundle, manifest: dict[str, Any], docker_client: Any, trap: Any, case: dict[str, Any]
) -> None:
    ev, files, limits = run_case(bundle, manifest, case, "docker")
    if ev.verdict != "invalid_submission":
        assert ev.provenance["runner"]["runner"] == "docker"
        assert ev.provenance["runner"]["image_digest"].startswith("sha256:")
    check_case(ev, case, files, limits, trap)
    if "late_cpu" in case:
        check_late_cpu(ev, case["late_cpu"])
    assert_no_leftovers(ev)


@pytest.mark.parametrize("case", [_param(c) for c in CASES if c.get("local")])
def test_case_locally(
    bundle: Bundle, manifest: dict[str, Any], trap: Any, case: dict[str, Any]
) -> None:
    ev, files, limits = run_case(bundle, manifest, case, "local")
    check_case(ev, case, files, limits, trap)


def test_worker_is_healthy_afterwards(bundle: Bundle) -> None:
    """Runs last in this module: a normal evaluation still works and nothing leaked."""
    files = [t.file for t in bundle.robo.trajectories_for("final")][:1]
    ev = evaluate_robo(
        bundle, CORPUS / "zero_bare", "final", runner="auto", jobs=1, trajectories=files
    )
    assert ev.verdict == "scored"
    assert ev.score is not None
    assert abs(ev.score - 100) < 1e-6
    now = _process_state()
    assert now["threads"] <= _BASELINE["threads"] + 1, (now, _BASELINE)
    grown = Counter(now["fds"]) - Counter(_BASELINE["fds"])
    assert sum(grown.values()) <= 4, f"file descriptors opened and not closed: {dict(grown)}"
    mine = list(DEFAULT_TMPFS_ROOT.glob(f"{os.getpid()}.*"))
    assert mine == []
    try:
        from sandbox.runners.docker import docker_client

        docker_client(timeout=5).close()
    except Exception:
        return  # no engine: nothing to leave behind
    assert sandbox_containers(owner_pid=os.getpid()) == []
