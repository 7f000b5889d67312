"""The evaluation's scratch directory (the unpacked participant code) is private to the worker and
does not outlive a crashed worker: the next evaluation on the host removes it."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sandbox_testkit import CORPUS

from sandbox.evaluate import evaluate_robo
from sandbox.runners.labels import process_start_time
from sandbox.scratch import MAX_AGE_S, PREFIX, host_tag, owner_prefix, stale_scratch
from simulators.bundle import Bundle

SLOW_CONTROLLER = """import time


class controller:
    def __init__(self, system, d_control):
        time.sleep(120)  # the worker is killed while this waits

    def get_input(self, state, position, target):
        return [0.0, 0.0]
"""
#: a worker process: evaluates the controller in argv[1] with its scratch under argv[2]
WORKER = """import sys
from pathlib import Path
from sandbox.evaluate import evaluate_robo
from simulators.bundle import default_bundle_path, load_bundle

bundle = load_bundle(default_bundle_path())
first = [t.file for t in bundle.robo.trajectories_for("validation")][:1]
evaluate_robo(bundle, Path(sys.argv[1]), "validation", runner="local", jobs=1,
              trajectories=first, workdir=Path(sys.argv[2]))
"""


def _scratch_dirs(parent: Path) -> list[Path]:
    return sorted(p for p in parent.iterdir() if p.name.startswith(PREFIX))


def _first(bundle: Bundle) -> list[str]:
    return [t.file for t in bundle.robo.trajectories_for("validation")][:1]


def test_the_scratch_directory_is_private_while_the_controller_runs(
    bundle: Bundle, tmp_path: Path
) -> None:
    seen: list[tuple[int, int]] = []

    def progress(done: int, total: int) -> None:
        for path in _scratch_dirs(tmp_path):
            seen.append((stat.S_IMODE(path.stat().st_mode), len(list(path.iterdir()))))

    ev = evaluate_robo(
        bundle, CORPUS / "zero_bare", "validation", runner="local", jobs=1,
        trajectories=_first(bundle), workdir=tmp_path, progress=progress,
    )  # fmt: skip
    assert ev.verdict == "scored", ev.message
    assert seen, "no scratch directory seen during the evaluation"
    assert {mode for mode, _ in seen} == {0o700}  # neither readable nor searchable by others
    assert all(n > 0 for _, n in seen)  # the submission was in it
    assert _scratch_dirs(tmp_path) == []  # removed at the end


def test_a_killed_workers_scratch_is_removed_by_the_next_evaluation(
    bundle: Bundle, tmp_path: Path
) -> None:
    controller = tmp_path / "slow" / "controller.py"
    controller.parent.mkdir()
    controller.write_text(SLOW_CONTROLLER)
    work = tmp_path / "work"
    work.mkdir()
    worker = subprocess.Popen(
        [sys.executable, "-c", WORKER, str(controller), str(work)], start_new_session=True
    )
    try:
        deadline = time.monotonic() + 60
        while not any((p / "submission").is_dir() for p in _scratch_dirs(work)):
            assert worker.poll() is None, "the worker ended before it was killed"
            assert time.monotonic() < deadline, "the worker never unpacked the submission"
            time.sleep(0.1)
    finally:
        os.killpg(worker.pid, signal.SIGKILL)  # the worker and its controller, as a crash would
        worker.wait(timeout=30)
    left = _scratch_dirs(work)
    assert len(left) == 1
    assert left[0].name.startswith(f"{PREFIX}{worker.pid}.")  # named for its owner
    assert (left[0] / "submission" / "controller.py").read_text() == SLOW_CONTROLLER

    ev = evaluate_robo(
        bundle, CORPUS / "zero_bare", "validation", runner="local", jobs=1,
        trajectories=_first(bundle), workdir=work,
    )  # fmt: skip
    assert ev.verdict == "scored", ev.message
    assert _scratch_dirs(work) == []


def test_only_the_scratch_of_owners_that_are_gone_is_stale(tmp_path: Path) -> None:
    me = os.getpid()
    live = tmp_path / f"{owner_prefix()}live"
    dead = tmp_path / f"{PREFIX}{me}.{int(process_start_time(me) or 0) + 1}.{host_tag()}-dead"
    other_host = tmp_path / f"{PREFIX}1.1.{'0' * 8 if host_tag() != '0' * 8 else '1' * 8}-x"
    legacy = tmp_path / f"{PREFIX}ab12cd34"
    for path in (live, dead, other_host, legacy):
        path.mkdir()
    (tmp_path / f"{PREFIX}linkxxxx").symlink_to(live)
    (tmp_path / f"{PREFIX}filexxxx").write_text("")
    (tmp_path / f"{PREFIX}load-tsrlntpj").mkdir()  # another tool's, sharing the prefix
    (tmp_path / "not-ours").mkdir()
    assert stale_scratch(tmp_path) == [dead]
    # those whose owner cannot be judged go once far older than any evaluation
    later = time.time() + MAX_AGE_S + 60
    assert sorted(stale_scratch(tmp_path, now=later)) == sorted([dead, other_host, legacy])


@pytest.mark.skipif(os.geteuid() != 0, reason="needs a second uid to own a directory")
def test_another_users_directory_is_never_taken(tmp_path: Path) -> None:
    theirs = tmp_path / f"{PREFIX}ab12cd34"
    theirs.mkdir()
    os.chown(theirs, 65534, 65534)
    assert stale_scratch(tmp_path, now=time.time() + 2 * MAX_AGE_S) == []
