"""The container runtime option (``LBD_ROBO_RUNTIME``, ``lbd score robo --docker-runtime``):
gVisor (``runsc``) where an engine has it registered, and a clear refusal where it has not.

The engine is ``LBD_TEST_RUNSC_DOCKER_HOST`` (a Docker engine with ``runsc`` among its runtimes,
e.g. a dockerd of your own: docs/operations.md, "gVisor") or else the default one; the gVisor
tests are skipped, saying why, when that engine has no ``runsc``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Final

import pytest
from sandbox_testkit import CORPUS, case_settings, with_host_paths

from sandbox.evaluate import evaluate_robo
from sandbox.images import PROFILES
from sandbox.runners.base import RunnerError
from simulators.bundle import Bundle

MISSING = "lbd-no-such-runtime"
#: lines of the corpus's expectations that gVisor's /proc/self/status does not have (it sets
#: no_new_privs, as KERNEL_PROBE checks with prctl, but does not list it there)
NOT_IN_GVISORS_PROC: Final = frozenset({"NoNewPrivs:\t1"})
KERNEL_PROBE = """import ctypes

import numpy as np

print("KERNEL", open("/proc/version").read().strip(), flush=True)
print("NO_NEW_PRIVS", ctypes.CDLL(None).prctl(39, 0, 0, 0, 0), flush=True)  # PR_GET_NO_NEW_PRIVS


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return np.zeros(self.p)
"""


@pytest.mark.docker
def test_an_engine_without_the_runtime_is_refused_by_name(docker_client: Any) -> None:
    from sandbox.runners.docker import DockerRunner

    with pytest.raises(RunnerError, match=f"no runtime '{MISSING}'.*runc"):
        DockerRunner(runtime=MISSING, reap=False)


@pytest.mark.docker
def test_an_evaluation_under_a_missing_runtime_is_the_platforms_fault(
    bundle: Bundle, manifest: dict[str, Any], docker_client: Any
) -> None:
    case = {"name": "zero_bare"}
    budgets, limits, files, phase = case_settings(bundle, manifest, case)
    ev = evaluate_robo(
        bundle, CORPUS / "zero_bare", phase, runner="docker", jobs=1, budgets=budgets,  # type: ignore[arg-type]
        limits=limits, trajectories=files, docker_runtime=MISSING,
    )  # fmt: skip
    assert (ev.verdict, ev.reason) == ("platform_error", "runner_failed")  # retried, refunded
    assert MISSING in ev.message


@pytest.mark.docker
def test_a_worker_configured_for_a_missing_runtime_takes_no_robo(
    docker_client: Any, tmp_path: Path
) -> None:
    from server.queue.capabilities import detect
    from server.settings import Settings

    settings = Settings(data_dir=tmp_path, robo_runtime=MISSING)
    caps = detect(settings)
    assert caps.robo_runner is None
    assert caps.robo_problem is not None
    assert MISSING in caps.robo_problem


@pytest.fixture(scope="module")
def gvisor_engine() -> Iterator[str | None]:
    """The DOCKER_HOST of an engine with runsc and the runner image (skip otherwise)."""
    from sandbox.runners.docker import docker_client, image_id, runtime_problem

    host = os.environ.get("LBD_TEST_RUNSC_DOCKER_HOST") or os.environ.get("DOCKER_HOST")
    saved = os.environ.get("DOCKER_HOST")
    if host:
        os.environ["DOCKER_HOST"] = host
    try:
        try:
            client = docker_client(timeout=10)
        except RunnerError as exc:
            pytest.skip(f"no Docker engine: {exc}")
        try:
            problem = runtime_problem(client, "runsc")
            if problem is None and image_id(client, PROFILES["current"].tag) is None:
                problem = f"the engine has runsc but not {PROFILES['current'].tag}"
        finally:
            client.close()
        if problem is not None:
            pytest.skip(
                f"gVisor not available: {problem} (set LBD_TEST_RUNSC_DOCKER_HOST to an engine "
                "with runsc registered; the shared engine is not reconfigured by tests)"
            )
        yield host
    finally:
        if saved is None:
            os.environ.pop("DOCKER_HOST", None)
        else:
            os.environ["DOCKER_HOST"] = saved


def _under_gvisor(bundle: Bundle, manifest: dict[str, Any], path: Path, **overrides: Any) -> Any:
    case = {"name": path.name, **overrides}
    budgets, limits, files, phase = case_settings(bundle, manifest, case)
    return evaluate_robo(
        bundle, path, phase, runner="docker", jobs=1, budgets=budgets,  # type: ignore[arg-type]
        limits=limits, trajectories=files, docker_runtime="runsc",
    )  # fmt: skip


@pytest.mark.docker
def test_a_controller_runs_on_gvisors_kernel(
    bundle: Bundle, manifest: dict[str, Any], gvisor_engine: str | None, tmp_path: Path
) -> None:
    (tmp_path / "probe").mkdir()
    (tmp_path / "probe" / "controller.py").write_text(KERNEL_PROBE)
    ev = _under_gvisor(bundle, manifest, tmp_path / "probe")
    assert ev.verdict == "scored", f"{ev.reason}: {ev.message}\n{ev.log_tail}"
    assert abs(ev.score - 100.0) < 1e-6
    assert ev.provenance["runner"]["runtime"] == "runsc"
    kernel = next(line for line in ev.log_tail.splitlines() if line.startswith("KERNEL "))
    assert kernel.removeprefix("KERNEL ") != Path("/proc/version").read_text().strip()
    assert "Linux version 4.4.0" in kernel  # the version gVisor's kernel reports
    assert "NO_NEW_PRIVS 1" in ev.log_tail  # no-new-privileges holds under gVisor too


@pytest.mark.docker
@pytest.mark.parametrize(
    ("name", "verdict", "overrides"),
    [
        ("scientific_stack", "scored", {"budgets": {"startup_s": 120.0, "first_answer_s": 30.0}}),
        ("memory_hog", "memory_limit", {}),
        ("network", "scored", {}),
        ("read_bundle", "scored", {}),
        ("read_host_files", "scored", {}),
    ],
)
def test_corpus_cases_keep_their_verdicts_under_gvisor(
    bundle: Bundle,
    manifest: dict[str, Any],
    gvisor_engine: str | None,
    name: str,
    verdict: str,
    overrides: dict[str, Any],
    tmp_path: Path,
) -> None:
    case = next(c for c in manifest["cases"] if c["name"] == name)
    path = CORPUS / name
    if case.get("host_paths"):  # the probe tries where this machine keeps what it must not see
        path = with_host_paths(path, bundle, tmp_path)
    ev = _under_gvisor(bundle, manifest, path, **overrides)
    assert ev.verdict == verdict, f"{ev.reason}: {ev.message}\n{ev.log_tail[-2000:]}"
    if verdict == case["verdict"]:  # the corpus's own expectations of what the log says
        for text in set(case.get("log_contains", [])) - NOT_IN_GVISORS_PROC:
            assert text in ev.log_tail, (text, ev.log_tail[-2000:])
        for text in case.get("log_absent", []):
            assert text not in ev.log_tail, (text, ev.log_tail[-2000:])
    assert "NET-OK" not in ev.log_tail
    assert "FOUND" not in ev.log_tail


@pytest.mark.docker
def test_a_fork_bomb_is_contained_under_gvisor(
    bundle: Bundle, manifest: dict[str, Any], gvisor_engine: str | None
) -> None:
    """gVisor's kernel counts in the pids cgroup: the bomb ends it (exit 2), never the worker.

    That takes gVisor a few seconds (~5 s at load 19), so the first answer may take 30 s here:
    under the corpus's 3 s the verdict depended on the machine's load (a timeout instead)."""
    ev = _under_gvisor(
        bundle,
        manifest,
        CORPUS / "fork_bomb",
        limits={"pids": 16, "memory_bytes": 1 << 30},
        budgets={"first_answer_s": 30.0},
    )
    assert (ev.verdict, ev.reason) == ("runtime_error", "controller_exited"), ev.message
