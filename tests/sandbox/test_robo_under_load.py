"""Issue 16 in the Docker runner: platform time is not the controller's, a stall is rerun, a
stall that lasts is a platform error, and jobs share the host's reserved cores.

The load is real and aimed: a busy process pinned to the core the episode was given (the
allocator is told which one), at a raised priority; for a stall, the controllers' cgroup parent
is given the least CPU weight beside it, so the controller sits runnable and does not run. Each
test takes one trajectory (200 steps) and a few seconds to a minute.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sandbox_testkit import CORPUS

from sandbox.budgets import Budgets
from sandbox.cores import CorePlan
from sandbox.evaluate import RoboEvaluation, evaluate_robo
from sandbox.runners.cgroups import CGROUP_ROOT, PARENT_CPU_SHARES, PARENT_NAME
from sandbox.runners.workdir import DEFAULT_TMPFS_ROOT
from sandbox.verdicts import Verdict
from simulators.bundle import Bundle
from tests.support.robo_episodes import run_policy

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from support.robo_controllers import burning_tracker

pytestmark = [pytest.mark.docker, pytest.mark.slow]

SPIN = "while True: pass"


@contextmanager
def hog(cpu: int, nice: int) -> Iterator[subprocess.Popen[bytes]]:
    """A busy process on ``cpu`` at ``nice``."""
    proc = subprocess.Popen(["taskset", "-c", str(cpu), "nice", "-n", str(nice), sys.executable,
                             "-c", SPIN])  # fmt: skip
    try:
        yield proc
    finally:
        proc.kill()
        proc.wait()


@pytest.fixture
def core(tmp_path: Path) -> CorePlan:
    """The last cpu, reserved for these tests alone (their own lock directory)."""
    if os.geteuid() != 0:
        pytest.skip("raising a competitor's priority needs root")
    cpus = CorePlan.from_setting("auto").cpus
    return CorePlan((cpus[-1],), tmp_path / "cores", cpus)


def one(bundle: Bundle) -> list[str]:
    return [t.file for t in bundle.robo.trajectories_for("final")][:1]


def evaluate(bundle: Bundle, path: Path, core: CorePlan, **budget: Any) -> RoboEvaluation:
    budgets = Budgets.from_track(bundle.robo, **budget)
    return evaluate_robo(
        bundle, path, "final", runner="docker", jobs=1, budgets=budgets, trajectories=one(bundle),
        cores=core,
    )  # fmt: skip


def reference_tracking(bundle: Bundle) -> float:
    """The tracking controller in this process, fed as the wire feeds it (rounded to 6 places)."""
    sys.path.insert(0, str(CORPUS / "tracking"))
    try:
        import controller as tracking  # type: ignore[import-not-found]
    finally:
        sys.path.pop(0)
    track = bundle.robo
    traj = track.trajectories_for("final")[0]
    system = track.system(traj.system)
    ctl = tracking.controller(system.name, system.control_dim)

    def policy(o, p, t):  # type: ignore[no-untyped-def]
        u = ctl.get_input(*(np.round(x, 6).reshape(-1, 1) for x in (o, p, t)))
        return np.round(np.asarray(u, dtype=np.float64).flatten(), 6)

    return float(run_policy(track, traj, policy).loss)


def test_platform_time_is_not_charged(
    bundle: Bundle, docker_client: Any, core: CorePlan, tmp_path: Path
) -> None:
    """A controller computing 60 ms per step, its core shared with a busier stranger: none of
    its answers is late, the score is the quiet one to the bit, the 60 ms are charged and the
    stranger's time is not (it shows as platform time)."""
    burner = burning_tracker(tmp_path / "burn60", 60)
    with hog(core.reserved[0], nice=-10):
        ev = evaluate(bundle, burner, core)
    assert ev.verdict is Verdict.SCORED, ev.message
    assert ev.late_steps == 0
    run = ev.runs[0]
    assert run.result.loss == reference_tracking(bundle)
    assert run.core == core.reserved[0]
    steps = slice(1, None)  # the first answer builds the controller and does not burn
    assert np.percentile(run.own_s[steps], 99) < 0.075
    assert np.median(run.own_s[steps]) > 0.059  # the 60 ms of CPU are charged
    assert np.median(run.platform_s[steps]) > 0.003  # the stranger's share of the core
    assert np.all(run.own_s[steps] >= run.cpu_s[steps] - 1e-9)
    timings = ev.provenance["trajectory_timings"][0]
    assert timings["own_ms"]["p99"] < 75
    # the summary shows the stranger's share as the steps do (its size beyond that is the
    # kernel scheduler's: one quiet CI run measured 9.7 ms at the 99th percentile)
    assert timings["platform_ms"]["p99"] > 3
    assert timings["late_by_cause"] == {"cpu": 0, "wait": 0, "platform": 0}
    assert ev.provenance["timing"]["rule"] == "own_time"


def test_strict_2021_keeps_the_wall_clock(
    bundle: Bundle, docker_client: Any, core: CorePlan, tmp_path: Path
) -> None:
    """The same load under --strict-2021 with the alarm of step 1 at 66 ms (the 2021 alarm
    ``factor * 80 ms * (200 - k)`` with a small factor): the stranger's time counts on the wall
    clock, the first answer past the alarm ends the evaluation, and the late step says that the
    platform, not the controller's 60 ms, made it late."""
    burner = burning_tracker(tmp_path / "burn60", 60)
    with hog(core.reserved[0], nice=-10):
        ev = evaluate(bundle, burner, core, strict_2021=True, strict_step_factor=0.066 / 0.08 / 199)
    assert (ev.verdict, ev.reason) == (Verdict.TIMEOUT, "late_answer")
    assert ev.provenance["timing"]["rule"] == "wall_clock_2021"
    late = ev.provenance["failure_late_steps"]
    assert len(late) == 1
    assert late[0]["own_s"] < late[0]["budget_s"], late  # within budget on its own time
    assert late[0]["cause"] == "platform"


@contextmanager
def starved(cpu: int, after_s: float = 0.5, for_s: float | None = None) -> Iterator[None]:
    """Hold every controller off ``cpu`` (they stay runnable: the platform's doing): once a
    controller this process started has bound its socket, wait ``after_s``, then, for ``for_s``
    seconds (None: until the end), run a busy process on that core and give the controllers'
    cgroup parent the least CPU weight the kernel allows beside it."""
    shares = CGROUP_ROOT / "cpu" / PARENT_NAME / "cpu.shares"
    if not shares.exists():
        pytest.skip(f"no cgroup v1 cpu controller at {shares.parent}")
    stop = threading.Event()

    def ours() -> bool:  # a socket of a controller that a child of this process started
        for socket in DEFAULT_TMPFS_ROOT.glob("*/socket"):
            owner = socket.parent.name.split(".", 1)[0]
            with contextlib.suppress(OSError, ValueError):
                stat = Path(f"/proc/{owner}/stat").read_text()
                if int(stat[stat.rfind(")") + 2 :].split()[1]) == os.getpid():
                    return True
        return False

    def starve() -> None:
        while not ours():
            if stop.wait(0.01):
                return
        if stop.wait(after_s):
            return
        with hog(cpu, nice=0):
            shares.write_text("2")
            try:
                stop.wait(for_s)
            finally:
                shares.write_text(str(PARENT_CPU_SHARES))

    thread = threading.Thread(target=starve, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
        shares.write_text(str(PARENT_CPU_SHARES))


def test_a_lasting_stall_is_a_platform_error_after_two_reruns(
    bundle: Bundle, docker_client: Any, core: CorePlan, tmp_path: Path
) -> None:
    """The controller held off its core for good: every attempt stalls past the backstop
    (lowered to twice the budget) with the controller within its budget; after the first run
    and two reruns the evaluation is the platform's failure, not the participant's."""
    burner = burning_tracker(tmp_path / "burn60", 60)
    with starved(core.reserved[0]):
        ev = evaluate(bundle, burner, core, backstop_factor=2.0, first_answer_s=1.0)
    assert (ev.verdict, ev.reason) == (Verdict.PLATFORM_ERROR, "platform_stalled"), ev.message
    assert ev.verdict.is_platform_fault
    assert ev.location is not None
    assert ev.location.trajectory == one(bundle)[0]
    assert "3 attempts" in ev.message


def test_a_stall_is_rerun_from_the_start_and_scores_as_if_quiet(
    bundle: Bundle, docker_client: Any, core: CorePlan, tmp_path: Path
) -> None:
    """The controller held off its core for a second: the trajectory stalls, is rerun once the
    core is back, and its result is exactly the quiet one; provenance records the stall."""
    burner = burning_tracker(tmp_path / "burn60", 60)
    with starved(core.reserved[0], for_s=1.0):
        ev = evaluate(bundle, burner, core, backstop_factor=2.0, first_answer_s=3.0)
    assert ev.verdict is Verdict.SCORED, ev.message
    run = ev.runs[0]
    assert run.result.loss == reference_tracking(bundle)
    assert 1 <= len(run.reruns) <= 2, ev.provenance["trajectory_timings"]
    assert all(r["wall_s"] >= 2.0 * r["budget_s"] for r in run.reruns)
    assert ev.provenance["reruns"][0]["trajectory"] == one(bundle)[0]
    assert ev.late_steps == 0


def test_jobs_wait_for_a_free_reserved_core(
    bundle: Bundle, docker_client: Any, core: CorePlan
) -> None:
    """Two jobs and one reserved core: they run one after the other on it, the second waits,
    and the score is the one job's."""
    files = [t.file for t in bundle.robo.trajectories_for("final")][:2]
    common: dict[str, Any] = {"runner": "docker", "trajectories": files, "cores": core}
    two = evaluate_robo(bundle, CORPUS / "tracking", "final", jobs=2, **common)
    single = evaluate_robo(bundle, CORPUS / "tracking", "final", jobs=1, **common)
    assert two.verdict is Verdict.SCORED, two.message
    assert two.score == single.score
    cores = two.provenance["job_cores"]
    assert [c["core"] for c in cores] == [core.reserved[0]] * 2
    # the job that asked second waited for the core (how long depends on when its process started)
    assert max(c["core_wait_s"] for c in cores) > 0
    assert all(c["harness_priority"] == "fifo 1" for c in cores)  # root: real-time
