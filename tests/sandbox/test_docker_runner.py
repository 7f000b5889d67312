"""The Docker runner's hardening as the engine reports it, the reaper, and the runner images."""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import time
from pathlib import Path
from typing import Any

import pytest
from sandbox_testkit import CORPUS, sandbox_containers
from support.lockfiles import read_lock

from sandbox.image.build import IMAGE_DIR, IMAGE_ENV, recipe_tag
from sandbox.images import PROFILES
from sandbox.runners import choose_runner
from sandbox.runners.base import LaunchSpec, ResourceLimits
from sandbox.runners.docker import CONTAINER_ENV, DockerRunner
from sandbox.runners.labels import (
    LABEL_DEADLINE,
    LABEL_OWNER,
    LABEL_RUN,
    LABEL_SANDBOX,
    owner_alive,
    process_start_time,
)
from sandbox.runners.reaper import Reaper
from sandbox.runners.seccomp import seccomp_option
from sandbox.runners.workdir import DEFAULT_TMPFS_ROOT
from sandbox.submission import inspect_path

pytestmark = pytest.mark.docker

LIMITS = ResourceLimits(
    memory_bytes=200 << 20, pids=50, cpus=0.5, tmp_bytes=4 << 20, shm_bytes=2 << 20
)


def spec_for(case: str, limits: ResourceLimits = LIMITS, **changes: Any) -> LaunchSpec:
    info = inspect_path(CORPUS / case)
    fields: dict[str, Any] = {
        "submission": CORPUS / case,
        "layout": info.layout,
        "entry": info.entry,
        "entry_args": info.entry_args,
        "limits": limits,
        "run_id": secrets.token_hex(6),
        "job": 0,
        "deadline": time.time() + 600,
        "image": PROFILES["current"].tag,
        "unpacked_bytes": info.unpacked_bytes,
        "files": info.files,
    }
    fields.update(changes)
    return LaunchSpec(**fields)


def test_every_hardening_flag_is_in_force(docker_client: Any) -> None:
    runner = DockerRunner(reap=False)
    spec = spec_for("never_bind")
    handle = runner.start(spec)
    try:
        container = docker_client.containers.get(handle.container.id)  # type: ignore[attr-defined]
        host = container.attrs["HostConfig"]
        config = container.attrs["Config"]
        assert host["NetworkMode"] == "none"
        assert host["ReadonlyRootfs"] is True
        assert host["CapDrop"] == ["ALL"]
        assert "no-new-privileges" in host["SecurityOpt"]
        assert seccomp_option() in host["SecurityOpt"]  # our profile, not Docker's default
        assert host["Privileged"] is False
        assert host["Memory"] == host["MemorySwap"] == LIMITS.memory_bytes
        assert host["PidsLimit"] == LIMITS.pids
        assert (host["CpuPeriod"], host["CpuQuota"]) == (10_000, 5_000)
        assert host["Init"] is True
        assert host["LogConfig"]["Type"] == "none"
        assert host["ShmSize"] == LIMITS.shm_bytes
        assert host["Tmpfs"]["/tmp"].startswith(f"size={LIMITS.tmp_bytes},")
        assert host["AutoRemove"] is False
        assert {u["Name"] for u in host["Ulimits"]} == {"core", "nofile"}
        assert config["User"] == "65534:65534"
        assert sorted(e.split("=", 1)[0] for e in config["Env"]) == sorted(
            {*CONTAINER_ENV, *IMAGE_ENV}
        )
        assert config["Labels"][LABEL_SANDBOX] == "1"
        assert config["Labels"][LABEL_RUN] == spec.run_id
        mounts = {m["Destination"]: m for m in container.attrs["Mounts"]}
        assert mounts["/submission"]["RW"] is False
        assert mounts["/work"]["RW"] is True
        workdir = Path(mounts["/work"]["Source"])
        assert workdir.parent == DEFAULT_TMPFS_ROOT
        options = next(
            line.split()[3]
            for line in Path("/proc/mounts").read_text().splitlines()
            if line.split()[1] == str(workdir)
        )
        for flag in ("nosymfollow", "nosuid", "nodev", "noexec"):
            assert flag in options.split(","), options
        assert (workdir / "wrapcontroller.py").is_file()  # the writable copy of the submission
        assert os.stat(workdir).st_uid == 65534
    finally:
        handle.stop()
        runner.close()
    assert sandbox_containers(spec.run_id) == []
    assert not workdir.exists()


def test_reaper_removes_orphans_and_keeps_live_controllers(docker_client: Any) -> None:
    image = PROFILES["current"].tag
    run = secrets.token_hex(6)

    def make(owner: str, deadline: float) -> Any:
        return docker_client.containers.create(
            image,
            ["python3", "-c", "import time; time.sleep(600)"],
            labels={LABEL_SANDBOX: "1", LABEL_RUN: run, LABEL_OWNER: owner, LABEL_DEADLINE: f"{deadline:.0f}",
                    "lbd.host": os.uname().nodename},
            network_mode="none",
        )  # fmt: skip

    from sandbox.runners.labels import owner_token

    dead_owner = make("999999999:12345", time.time() + 600)
    expired = make(owner_token(), time.time() - 1)
    alive = make(owner_token(), time.time() + 600)
    try:
        removed = Reaper(docker_client, DEFAULT_TMPFS_ROOT).reap_orphans()
        left = set(sandbox_containers(run))
        assert removed >= 2
        assert dead_owner.id not in left
        assert expired.id not in left
        assert alive.id in left
    finally:
        for container in (dead_owner, expired, alive):
            with contextlib.suppress(Exception):
                container.remove(force=True)


def test_a_zombie_owner_is_dead_to_the_reaper() -> None:
    """A killed owner that its parent has not collected yet (a zombie) never cleans up: its
    containers are orphans, though its pid and start time still read as before."""
    import subprocess

    child = subprocess.Popen(["sleep", "60"])
    token = f"{child.pid}:{process_start_time(child.pid)}"
    assert owner_alive(token)
    child.kill()
    stat = Path(f"/proc/{child.pid}/stat")
    deadline = time.time() + 10
    while time.time() < deadline and stat.read_text().rpartition(")")[2].split()[0] != "Z":
        time.sleep(0.01)  # SIGKILL takes effect soon, not at once; it stays a zombie until waited
    assert process_start_time(child.pid) == token.partition(":")[2]
    assert not owner_alive(token)
    child.wait()
    assert not owner_alive(token)


def test_runner_images_have_no_shell_and_run_unprivileged(docker_client: Any) -> None:
    import docker.errors

    for profile in PROFILES.values():
        image = docker_client.images.get(profile.tag)
        assert image.attrs["Config"]["User"] == "65534:65534"
        env = dict(e.split("=", 1) for e in image.attrs["Config"]["Env"])
        assert env["OMP_NUM_THREADS"] == env["OPENBLAS_NUM_THREADS"] == "1"
        assert recipe_tag(profile.name) in image.tags  # built from the pins in the repo
        for shell in ("/bin/sh", "/bin/bash", "/usr/bin/dash"):
            container = docker_client.containers.create(
                profile.tag, entrypoint=[shell], command=["-c", "true"], network_mode="none"
            )
            try:
                with pytest.raises(docker.errors.APIError, match="no such file"):
                    container.start()
            finally:
                container.remove(force=True)
        if profile.runtime == "r":
            program = profile.interpreter.program  # R without its shell front end
            probe = 'cat(R.version$major, Sys.info()[["effective_user"]], "\\n")'
            out = docker_client.containers.run(
                profile.tag,
                entrypoint=[program[0]],
                command=[*program[1:], "-e", probe],
                environment=dict(profile.environment),
                tmpfs={"/tmp": "size=8m"},
                remove=True,
                network_mode="none",
            )
            assert out.decode().split() == ["4", "nobody"]
            continue
        out = docker_client.containers.run(
            profile.tag,
            ["python3", "-c", "import sys, os; print(sys.version.split()[0], os.getuid())"],
            remove=True,
            network_mode="none",
        )
        version, uid = out.decode().split()
        assert profile.python_version is not None
        assert version.startswith(profile.python_version + ".")
        assert uid == "65534"


def test_auto_prefers_docker_and_maps_the_2021_profile(docker_client: Any) -> None:
    choice = choose_runner("auto", "2021")
    assert (choice.config.name, choice.image, choice.profile) == (
        "docker",
        "lbd-runner:2021",
        "2021",
    )
    missing = choose_runner("auto", "2021", images={"2021": "lbd-runner:not-built-here"})
    assert missing.image == "lbd-runner:current"
    assert "not built" in missing.warnings[0]
    fallback = choose_runner("auto", "current", images={"current": "lbd-runner:not-built-here"})
    assert fallback.config.name == "local"
    assert "does NOT isolate" in fallback.warnings[0]


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def test_a_killed_worker_leaves_nothing_the_reaper_does_not_remove(tmp_path: Path) -> None:
    """kill -9 of the worker mid-evaluation, with the job process that drives its controller:
    the container and tmpfs outlive them until the next reaper pass (any Docker runner's start,
    its timer, or `lbd runner reap`) removes them."""
    import signal
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[2]
    worker = subprocess.Popen(
        [sys.executable, "-m", "server.cli.main", "score", "robo", str(CORPUS / "sleep_first_answer"),
         "--runner", "docker", "--jobs", "1", "--phase", "final"],
        cwd=repo, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    owner = None
    try:
        deadline = time.time() + 60
        while time.time() < deadline and owner is None:
            owner = next(
                (c for c in _children(worker.pid) if sandbox_containers(owner_pid=c)), None
            )
            time.sleep(0.2)
        assert owner is not None, "the worker's job process never started its controller"
        workdirs = list(DEFAULT_TMPFS_ROOT.glob(f"{owner}.*"))
        assert workdirs
    finally:
        os.killpg(worker.pid, signal.SIGKILL)  # the worker and its job process at once
        worker.wait(timeout=10)
    # the job process, reparented, may take a moment to die on a busy machine (SIGKILL is
    # delivered, not instant): the reaper judges a dying owner alive, a zombie dead
    deadline = time.time() + 30
    while time.time() < deadline and owner_alive(f"{owner}:{process_start_time(owner)}"):
        time.sleep(0.1)
    assert sandbox_containers(owner_pid=owner)  # orphaned, still there
    code = subprocess.run(
        [sys.executable, "-m", "server.cli.main", "runner", "reap"],
        cwd=repo,
        capture_output=True,
        text=True,
        check=False,
    )
    assert code.returncode == 0, code.stderr
    assert "removed" in code.stdout
    assert sandbox_containers(owner_pid=owner) == []
    assert not any(p.exists() for p in workdirs)


def test_a_killed_worker_alone_leaves_its_job_process_to_clean_up() -> None:
    """kill -9 of the worker alone: its job process sees its parent go (its stdin closes),
    stops the controller and removes the container and tmpfs itself, without a reaper."""
    import signal
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[2]
    worker = subprocess.Popen(
        [sys.executable, "-m", "server.cli.main", "score", "robo", str(CORPUS / "sleep_first_answer"),
         "--runner", "docker", "--jobs", "1", "--phase", "final"],
        cwd=repo, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    owner = None
    try:
        deadline = time.time() + 60
        while time.time() < deadline and owner is None:
            owner = next(
                (c for c in _children(worker.pid) if sandbox_containers(owner_pid=c)), None
            )
            time.sleep(0.2)
        assert owner is not None, "the worker's job process never started its controller"
    finally:
        worker.send_signal(signal.SIGKILL)
        worker.wait(timeout=10)
    deadline = time.time() + 30
    while time.time() < deadline and (
        sandbox_containers(owner_pid=owner) or Path(f"/proc/{owner}").exists()
    ):
        time.sleep(0.2)
    assert sandbox_containers(owner_pid=owner) == []
    assert not list(DEFAULT_TMPFS_ROOT.glob(f"{owner}.*"))


def _orphan(client: Any, run: str) -> Any:
    """A (created, never started) controller container whose owner process is long gone."""
    import socket

    return client.containers.create(
        PROFILES["current"].tag,
        ["python3", "-c", "pass"],
        labels={LABEL_SANDBOX: "1", LABEL_RUN: run, LABEL_OWNER: "999999999:12345",
                LABEL_DEADLINE: f"{time.time() + 600:.0f}", "lbd.host": socket.gethostname()},
        network_mode="none",
    )  # fmt: skip


def test_runner_reaps_orphans_at_start_on_its_timer_and_at_close(docker_client: Any) -> None:
    run = secrets.token_hex(6)
    at_start = _orphan(docker_client, run)
    timed = closing = None
    runner = DockerRunner(reap=True, reap_interval_s=0.3)
    try:
        assert at_start.id not in sandbox_containers(run)  # the constructor reaped it
        timed = _orphan(docker_client, run)
        deadline = time.monotonic() + 20
        while timed.id in sandbox_containers(run) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert timed.id not in sandbox_containers(run), "the periodic reaper never ran"
    finally:
        runner.close()
    quiet = DockerRunner(reap=True, reap_interval_s=3600)  # its timer will not fire in this test
    try:
        closing = _orphan(docker_client, run)
        assert closing.id in sandbox_containers(run)
    finally:
        quiet.close()
    assert sandbox_containers(run) == []  # close() reaped it
    for container in (at_start, timed, closing):
        if container is not None:
            with contextlib.suppress(Exception):
                container.remove(force=True)


def _pins(profile: str) -> dict[str, str]:
    lock = read_lock(IMAGE_DIR / PROFILES[profile].requirements)  # type: ignore[index]
    return {name: pin.version for name, pin in lock.items()}


@pytest.mark.parametrize("profile", [p.name for p in PROFILES.values() if p.requirements])
def test_runner_images_carry_exactly_the_pinned_libraries(docker_client: Any, profile: str) -> None:
    """What the image's interpreter imports is what sandbox/image/requirements-*.txt pins."""
    script = (
        "import json, importlib.metadata as m; print(json.dumps("
        "{d.metadata['Name'].lower().replace('_', '-'): d.version for d in m.distributions()}))"
    )
    out = docker_client.containers.run(
        PROFILES[profile].tag,
        ["python3", "-c", script],
        remove=True,
        network_mode="none",  # type: ignore[index]
    )
    installed = json.loads(out)
    pins = _pins(profile)
    assert {"numpy", "scipy", "scikit-learn", "onnxruntime", "joblib", "pyzmq"} <= set(pins)
    assert {name: installed.get(name) for name in pins} == pins


def test_forced_docker_without_its_image_is_a_platform_error(
    bundle: Any, docker_client: Any
) -> None:
    from sandbox.evaluate import evaluate_robo
    from sandbox.verdicts import Verdict

    files = [t.file for t in bundle.robo.trajectories_for("validation")][:1]
    ev = evaluate_robo(
        bundle, CORPUS / "zero_bare", "validation", runner="docker", trajectories=files,
        images={"current": "lbd-runner:not-built-here"},
    )  # fmt: skip
    assert (ev.verdict, ev.reason) == (Verdict.PLATFORM_ERROR, "runner_unavailable")
    assert "lbd-runner:not-built-here is missing" in ev.message
    assert "lbd runner build" in ev.message


def test_lbd_runner_build_prints_the_image_digest(docker_client: Any) -> None:
    """``--if-missing`` with the recipe already built (scripts/test.sh built it): no rebuild,
    the tag and the digest the engine reports."""
    from click.testing import CliRunner

    from server.cli.main import cli

    result = CliRunner().invoke(cli, ["runner", "build", "--profile", "current", "--if-missing"])
    assert result.exit_code == 0, result.output
    digest = docker_client.images.get(PROFILES["current"].tag).id
    assert f"lbd-runner:current {digest} (up to date" in result.stdout
    assert result.stdout.split()[1].startswith("sha256:")
    many = CliRunner().invoke(cli, ["runner", "build", "--profile", "all", "--tag", "x:y"])
    assert many.exit_code == 2
    assert "--tag names one image" in many.stderr
