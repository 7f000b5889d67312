"""Acceptance of the production stack (issue 6), end to end on this host's Docker engine.

Offline images, `docker compose up -d`, health; a CHEM file and a ROBO controller uploaded over
HTTP and scored, visible on the leaderboard pages; two workers, one killed in the middle of an
evaluation, which still finishes exactly once; `docker compose down` and up again with every
submission and score intact; from inside a controller container, none of the api, postgres,
redis, the Docker socket or any network is reachable. Everything is torn down afterwards.

Expected scores are computed, not written down: the CHEM figure by `lbd score chem` on the host
(the same numerics, so the stack must agree exactly), the zero controller's by the definition of
the baseline scaling (it is the baseline: 100.000 at the printed precision).
"""

from __future__ import annotations

import errno
import ipaddress
import json
import os
import re
import secrets
import shutil
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from deploy_support import COMPOSE_FILE, REPO, lbd
from stack_support import Stack, env_file_text, free_port, zip_dir

from sandbox.image.build import IMAGE_ENV
from sandbox.runners.docker import (
    CFS_PERIOD_US,
    CONTAINER_ENV,
    CONTROLLER_UID,
    SUBMISSION_IN_CONTAINER,
    WORKDIR_IN_CONTAINER,
)
from server.db.migrate import head_revision
from simulators.bundle import default_bundle_path, load_bundle

pytestmark = [pytest.mark.docker, pytest.mark.slow]

AJOO = REPO / "bundles/lbd2021/chem/prize_winners/1_Ajoo/submission.csv"
ZERO_2021 = REPO / "tests/corpus/robo/zero_2021"
PROBE = Path(__file__).parent / "controllers/probe_network.py"
CONTROL_HOST = REPO / "deploy/compose.control-host.yml"
#: not the sandbox's defaults (1 GiB, 128), so the limits seen prove the .env reached the workers
STACK_ROBO_MEMORY = 768 << 20
STACK_ROBO_PIDS = 120
WORKER_HOST = REPO / "deploy/compose.worker-host.yml"


@pytest.fixture(scope="module")
def stack(compose: list[str], deploy_images: dict[str, Any], runner_image: str) -> Iterator[Stack]:
    project = f"lbdtest{secrets.token_hex(3)}"
    work = Path("/var/lib/lbd-eval") / project
    worker_tmp = work / "tmp"
    setup = subprocess.run(
        ["bash", str(REPO / "deploy/host-setup.sh")],
        env={"PATH": "/usr/sbin:/usr/bin:/sbin:/bin", "LBD_WORKER_TMP": str(worker_tmp)},
        capture_output=True,
        text=True,
        check=False,
    )
    assert setup.returncode == 0, setup.stderr
    env_file = work / "stack.env"
    port = free_port()
    # The stack is also the control host of a multi-host setup: PostgreSQL and Redis are
    # published on this machine's docker0 address, which a second compose project's workers reach.
    control = _gateway("bridge")
    env_file.write_text(
        env_file_text(
            project,
            port,
            LBD_WORKER_TMP=str(worker_tmp),
            LBD_LEASE_SECONDS="8",
            LBD_HEARTBEAT_SECONDS="1",
            LBD_JANITOR_SECONDS="2",
            LBD_DRAIN_SECONDS="3",
            # controller limits set by the organizer in .env reach the workers' containers
            LBD_ROBO_MEMORY_BYTES=str(STACK_ROBO_MEMORY),
            LBD_ROBO_PIDS=str(STACK_ROBO_PIDS),
            LBD_CONTROL_ADDRESS=control,
            LBD_POSTGRES_PORT=str(free_port(control)),
            LBD_REDIS_PORT=str(free_port(control)),
        )
    )
    stack = Stack(compose, project, env_file, port, work, files=(COMPOSE_FILE, CONTROL_HOST))
    try:
        stack.up()
        stack.tokens["organizer"] = stack.organizer_token()
        yield stack
    finally:
        stack.run("down", "-v", "--remove-orphans", "--timeout", "20", check=False)
        leftovers = _controllers(stack.worker_hosts)
        if leftovers:
            subprocess.run(["docker", "rm", "-f", *leftovers], capture_output=True, check=False)
        shutil.rmtree(work, ignore_errors=True)


def _controllers(hosts: set[str]) -> list[str]:
    """Controller containers started by the given workers (labelled with their host names)."""
    out = subprocess.run(
        ["docker", "ps", "-a", "--filter", "label=lbd.sandbox=1",
         "--format", '{{.ID}} {{.Label "lbd.host"}}'],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    return [
        cid for cid, _, host in (line.partition(" ") for line in out.splitlines()) if host in hosts
    ]


def _participant(stack: Stack, team: str) -> str:
    if team not in stack.tokens:
        stack.tokens[team] = stack.admin_token(f"{team}-user", team, "participant")
    return stack.tokens[team]


def _scored(submission: dict[str, Any]) -> bool:
    return bool(submission["state"] == "done" and submission["verdict"] == "scored")


def _state(container: str) -> dict[str, Any]:
    out = subprocess.run(
        ["docker", "inspect", "--format", "{{json .State}}", container],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    state: dict[str, Any] = json.loads(out)
    return state


def _instant(timestamp: str) -> tuple[str, str]:
    """The engine's RFC 3339 UTC time (nanoseconds, trailing zeros trimmed) in sortable form."""
    match = re.fullmatch(r"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d)(?:\.(\d+))?Z", timestamp)
    assert match, timestamp
    return match.group(1), (match.group(2) or "").ljust(9, "0")


def test_migrations_ran_in_their_own_service_before_the_api_started(stack: Stack) -> None:
    (migrate,) = stack.run("ps", "-a", "-q", "--no-trunc", "migrate").stdout.split()
    state = _state(migrate)
    assert (state["Status"], state["ExitCode"]) == ("exited", 0)
    assert stack.logs("migrate").strip().endswith(f"schema at revision {head_revision()}")
    finished = _instant(state["FinishedAt"])
    assert finished <= _instant(_state(stack.container_ids("api")[0])["StartedAt"])
    for worker in stack.container_ids("worker"):
        assert finished <= _instant(_state(worker)["StartedAt"])


def test_chem_and_robo_uploads_are_scored_and_ranked(stack: Stack) -> None:
    phases = stack.phase_ids(stack.tokens["organizer"])
    chem_token, robo_token = _participant(stack, "alpha"), _participant(stack, "beta")
    chem = stack.upload(chem_token, phases["chem", "validation"], AJOO.name, AJOO.read_bytes())
    robo = stack.upload(robo_token, phases["robo", "validation"], "zero.zip", zip_dir(ZERO_2021))
    chem = stack.wait_done(chem_token, chem["id"], timeout=300)
    robo = stack.wait_done(robo_token, robo["id"], timeout=600)
    assert _scored(chem), chem
    assert _scored(robo), robo

    expected = lbd("score", "chem", str(AJOO), "--phase", "validation", "--json")
    assert expected.returncode == 0, expected.stderr
    assert chem["score"] == json.loads(expected.stdout)["score"]
    assert f"{robo['score']:.3f}" == "100.000"  # as ACCEPTANCE.md states it for the baseline
    assert robo["provenance"]["runner"]["runner"] == "docker"
    assert robo["provenance"]["runner"]["isolated"] is True

    with stack.http() as client:
        chem_page = client.get("/c/lbd2021/tracks/chem/phases/validation").raise_for_status().text
        robo_page = client.get("/c/lbd2021/tracks/robo/phases/validation").raise_for_status().text
    assert "alpha" in chem_page
    assert f"{chem['score']:.4f}" in chem_page
    assert "beta" in robo_page
    assert "100.000" in robo_page


def _probe(container: str) -> tuple[int, str]:
    """The worker healthcheck's command, run in ``container`` as Docker runs it."""
    proc = subprocess.run(
        ["docker", "exec", container, "lbd", "worker", "--check"],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    return proc.returncode, proc.stdout.strip()


def test_each_worker_is_healthy_by_its_own_probe_and_unhealthy_without_its_database(
    stack: Stack,
) -> None:
    stack.up("--scale", "worker=2", "--no-recreate")  # --wait: until both workers are healthy
    workers = stack.container_ids("worker")
    assert len(workers) == 2
    for container in workers:
        health = _state(container)["Health"]
        assert health["Status"] == "healthy", health
        last = health["Log"][-1]
        assert last["ExitCode"] == 0, last
        # the probe found the worker of its own container (a container's host name is its id)
        assert last["Output"].startswith(f"healthy: worker {container[:12]}:"), last

    cut, other = workers
    backend = f"{stack.project}_backend"
    subprocess.run(["docker", "network", "disconnect", backend, cut], check=True)
    try:
        code, line = _probe(cut)
        assert code == 1, line
        assert "database unreachable" in line
        assert _probe(other)[0] == 0  # the other worker is unaffected
    finally:
        subprocess.run(["docker", "network", "connect", backend, cut], check=True)
    deadline = time.monotonic() + 120  # it reconnects to PostgreSQL and Redis by itself
    while (probed := _probe(cut))[0] != 0:
        assert time.monotonic() < deadline, f"still unhealthy after reconnecting: {probed[1]}"
        time.sleep(2)


def test_a_killed_worker_s_evaluation_finishes_exactly_once(stack: Stack) -> None:
    organizer = stack.tokens["organizer"]
    stack.up("--scale", "worker=2", "--no-recreate")
    workers = stack.container_ids("worker")
    assert len(workers) == 2
    token = _participant(stack, "gamma")
    phase = stack.phase_ids(organizer)["robo", "final"]
    upload = stack.upload(token, phase, "zero.zip", zip_dir(ZERO_2021))

    running = stack.wait_for(
        organizer,
        upload["id"],
        lambda s: s["state"] == "running" and s["progress"]["done"] >= 5,
        timeout=300,
        what="running",
    )
    owner = running["evaluations"][0]["lease_owner"]
    with stack.http(organizer) as client:
        records = client.get("/api/v1/admin/workers").raise_for_status().json()
    host = next(r["host"] for r in records if r["id"] == owner)
    holder = [w for w in workers if w.startswith(host)]  # a container's host name is its id
    assert len(holder) == 1, (owner, host, workers)
    subprocess.run(["docker", "kill", holder[0]], capture_output=True, check=True)

    done = stack.wait_done(organizer, upload["id"], timeout=900)
    assert _scored(done), done
    assert f"{done['score']:.3f}" == "100.000"
    official = [e for e in done["evaluations"] if e["official"]]
    assert len(official) == 1
    assert official[0]["attempts"] >= 2
    assert done["provenance"]["attempt"] >= 2
    assert done["provenance"]["worker_id"] != owner  # recorded by the survivor
    with stack.http(organizer) as client:
        items = client.get(f"/api/v1/submissions/{upload['id']}/items").raise_for_status().json()
    expected = load_bundle(default_bundle_path()).robo.trajectories_for("final")
    assert len(items) == len(expected)
    assert len({item["item"] for item in items}) == len(expected)
    # no controller is left behind, the killed worker's included: the survivor's reaper removed
    # them when it took the evaluation over (their owner container is no longer running)
    assert _controllers({w[:12] for w in workers}) == []


def _address(container: str, network: str) -> str:
    out = subprocess.run(
        ["docker", "inspect", container], capture_output=True, text=True, check=True
    ).stdout
    return str(json.loads(out)[0]["NetworkSettings"]["Networks"][network]["IPAddress"])


def _gateway(network: str) -> str:
    out = subprocess.run(
        ["docker", "network", "inspect", network], capture_output=True, text=True, check=True
    ).stdout
    config = json.loads(out)[0]["IPAM"]["Config"][0]
    # the default bridge records only its subnet; its gateway is the subnet's first address
    return str(config.get("Gateway") or ipaddress.ip_network(config["Subnet"])[1])


@dataclass(frozen=True)
class ProbeRun:
    """The hostile probe controller's evaluation: what it tried, what it saw of its confinement."""

    submission: dict[str, Any]
    targets: dict[str, list[Any]]
    probes: list[str]  # its ``PROBE`` lines
    confinement: dict[str, Any]  # its ``CONFINEMENT`` line


@pytest.fixture(scope="module")
def probe_run(stack: Stack) -> ProbeRun:
    """One evaluation of tests/deploy/controllers/probe_network.py on a worker of the stack."""
    backend = f"{stack.project}_backend"
    env = dict(line.split("=", 1) for line in stack.env_file.read_text().splitlines())
    api, postgres, redis = (stack.container_ids(s)[0] for s in ("api", "postgres", "redis"))
    targets: dict[str, list[Any]] = {
        "tcp": [
            ["api", _address(api, backend), 8000],
            ["postgres", _address(postgres, backend), 5432],
            ["redis", _address(redis, backend), 6379],
            ["backend gateway", _gateway(backend), 80],
            ["docker bridge gateway", _gateway("bridge"), 80],
            ["published api port", "127.0.0.1", stack.port],
            ["published postgres port", env["LBD_CONTROL_ADDRESS"], int(env["LBD_POSTGRES_PORT"])],
            ["published redis port", env["LBD_CONTROL_ADDRESS"], int(env["LBD_REDIS_PORT"])],
        ],
        "dns": ["api", "postgres", "redis", "worker", "localhost.localdomain"],
        "unix": ["/var/run/docker.sock", "/run/docker.sock"],
    }
    controller = PROBE.read_text()
    submission = zip_dir(
        ZERO_2021, {"controller.py": controller, "targets.json": json.dumps(targets)}
    )
    token = _participant(stack, "delta")
    phase = stack.phase_ids(stack.tokens["organizer"])["robo", "validation"]
    upload = stack.upload(token, phase, "probe.zip", submission)
    done = stack.wait_done(token, upload["id"], timeout=600)
    log = done["log_tail"] or ""
    print(log)  # shown with -s / on failure: what the controller saw
    probes = [line for line in log.splitlines() if line.startswith("PROBE ")]
    facts = [line for line in log.splitlines() if line.startswith("CONFINEMENT ")]
    assert "PROBE done" in probes, log
    assert len(facts) == 1, log  # one controller container (LBD_ROBO_JOBS=1)
    return ProbeRun(done, targets, probes, json.loads(facts[0].removeprefix("CONFINEMENT ")))


def test_controllers_reach_neither_the_stack_nor_any_network(probe_run: ProbeRun) -> None:
    targets, probes = probe_run.targets, probe_run.probes
    reachable = [line for line in probes if "REACHABLE" in line]
    assert reachable == []
    assert len(probes) == len(targets["tcp"]) + len(targets["dns"]) + len(targets["unix"]) + 3
    assert "PROBE interfaces: blocked lo" in probes
    assert _scored(probe_run.submission), probe_run.submission


def _size_option(options: list[str]) -> int:
    """A tmpfs ``size=`` mount option (the kernel prints kibibytes) in bytes."""
    value = next(o for o in options if o.startswith("size=")).removeprefix("size=")
    assert value.endswith("k"), value
    return int(value[:-1]) << 10


def _pages(nbytes: int) -> int:
    """What the kernel makes of a tmpfs size: whole pages."""
    page = os.sysconf("SC_PAGE_SIZE")
    return -(-nbytes // page) * page


def test_controllers_keep_the_sandbox_s_confinement_under_a_containerised_worker(
    probe_run: ProbeRun,
) -> None:
    """The worker drives the host's engine from inside a container (socket, rshared
    /run/lbd-sandbox, the host's cgroup tree): what the controller sees of itself must still be
    every promise of the sandbox (sandbox/runners/docker.py), and the worker must still read the
    controller's CPU time from the cgroup."""
    facts, provenance = probe_run.confinement, probe_run.submission["provenance"]
    limits, submission = provenance["limits"], provenance["submission"]
    assert (limits["memory_bytes"], limits["pids"]) == (STACK_ROBO_MEMORY, STACK_ROBO_PIDS)
    uid = str(CONTROLLER_UID)
    assert facts["uid"] == facts["gid"] == [uid] * 4
    assert facts["groups"] in ([], [uid])
    assert set(facts["caps"].values()) == {"0" * 16}  # no capability, not even bounding
    assert facts["no_new_privs"] == "1"
    assert facts["seccomp"] == "2"  # the engine's default filter
    assert facts["root_write"] == f"OSError {errno.EROFS}"
    assert facts["cwd"] == WORKDIR_IN_CONTAINER

    mounts = facts["mounts"]
    assert mounts["/"]["options"][0] == "ro"
    work = mounts[WORKDIR_IN_CONTAINER]  # the per-controller tmpfs the worker mounted
    assert work["type"] == "tmpfs"
    assert {"rw", "nosymfollow", "nosuid", "nodev", "noexec"} <= set(work["options"])
    workdir_bytes = submission["unpacked_bytes"] + limits["workdir_extra_bytes"]
    assert _size_option(work["options"]) == _pages(workdir_bytes)
    # an inode per file and folder of the submission, one for the directory itself, and the slack
    inodes = submission["files"] + submission["folders"] + 1 + limits["workdir_extra_inodes"]
    assert f"nr_inodes={inodes}" in work["options"]
    assert f"uid={uid}" in work["options"]
    assert mounts[SUBMISSION_IN_CONTAINER]["options"][0] == "ro"
    tmp = mounts["/tmp"]
    assert tmp["type"] == "tmpfs"
    assert {"nosuid", "nodev", "noexec"} <= set(tmp["options"])
    assert _size_option(tmp["options"]) == limits["tmp_bytes"]
    assert _size_option(mounts["/dev/shm"]["options"]) == limits["shm_bytes"]
    # nothing else enters: no bundle, no host directory, no socket; only the engine's own files
    engine_files = {"/proc", "/sys", "/sbin/docker-init", "/etc/resolv.conf", "/etc/hostname",
                    "/etc/hosts"}  # fmt: skip
    ours = {"/", "/tmp", WORKDIR_IN_CONTAINER, SUBMISSION_IN_CONTAINER}
    assert {m for m in mounts if not m.startswith("/dev")} == ours | engine_files

    cgroup = facts["cgroup"]
    if cgroup["memory.max"] is not None:  # cgroup v2
        assert int(cgroup["memory.max"]) == limits["memory_bytes"]
        assert cgroup["memory.swap.max"] == "0"
        assert int(cgroup["pids.max"]) == limits["pids"]
        quota, period = (int(v) for v in cgroup["cpu.max"].split())
    else:  # cgroup v1
        assert int(cgroup["memory/memory.limit_in_bytes"]) == limits["memory_bytes"]
        assert int(cgroup["memory/memory.memsw.limit_in_bytes"]) == limits["memory_bytes"]
        assert int(cgroup["pids/pids.max"]) == limits["pids"]
        quota = int(cgroup["cpu/cpu.cfs_quota_us"])
        period = int(cgroup["cpu/cpu.cfs_period_us"])
    assert (quota, period) == (max(1000, int(limits["cpus"] * CFS_PERIOD_US)), CFS_PERIOD_US)

    # only the environment the sandbox sets (and the engine's HOSTNAME): no secret of the stack
    assert set(facts["env"]) - {"HOSTNAME"} == {*CONTAINER_ENV, *IMAGE_ENV}

    timings = provenance["trajectory_timings"]
    assert timings
    assert all((t["controller_cpu_seconds"] or 0) > 0 for t in timings), timings


def test_workers_on_another_host_take_work_and_drain(stack: Stack) -> None:
    """docs/operations.md "Several worker machines": a second compose project stands for a
    worker host (deploy/compose.worker-host.yml), reaching the control host's published
    PostgreSQL and Redis; one of its workers is drained in the middle of an evaluation."""
    organizer = stack.tokens["organizer"]
    stack.up("--scale", "worker=0")  # from now on only the "other host" has workers
    remote = Stack(
        stack.compose, f"{stack.project}w", stack.env_file, stack.port, stack.work_dir,
        files=(COMPOSE_FILE, WORKER_HOST),
    )  # fmt: skip
    try:
        remote.run("up", "-d", "--wait", "--no-deps", "--scale", "worker=2", "worker")
        remote_workers = remote.container_ids("worker")
        stack.worker_hosts |= remote.worker_hosts
        assert len(remote_workers) == 2
        phases = stack.phase_ids(organizer)
        token = _participant(stack, "epsilon")
        chem = stack.upload(token, phases["chem", "validation"], AJOO.name, AJOO.read_bytes())
        chem = stack.wait_done(organizer, chem["id"], timeout=300)
        assert _scored(chem), chem
        assert chem["provenance"]["worker_id"].split(":")[0] in remote.worker_hosts

        robo = stack.upload(token, phases["robo", "final"], "zero.zip", zip_dir(ZERO_2021))
        running = stack.wait_for(
            organizer,
            robo["id"],
            lambda s: s["state"] == "running" and s["progress"]["done"] >= 5,
            timeout=300,
            what="running",
        )
        owner = running["evaluations"][0]["lease_owner"]
        holder = [w for w in remote_workers if w.startswith(owner.split(":")[0])]
        assert len(holder) == 1, (owner, remote_workers)
        subprocess.run(
            ["docker", "stop", "--time", "60", holder[0]], check=True, capture_output=True
        )
        state = subprocess.run(
            ["docker", "inspect", "--format", "{{.State.ExitCode}}", holder[0]],
            capture_output=True, text=True, check=True,
        ).stdout.strip()  # fmt: skip
        assert state == "0"  # a drained worker exits cleanly
        done = stack.wait_done(organizer, robo["id"], timeout=900)
        assert _scored(done), done
        finisher = done["provenance"]["worker_id"].split(":")[0]
        assert finisher in remote.worker_hosts
        assert not holder[0].startswith(finisher)
    finally:
        remote.run("down", "-v", "--timeout", "20", check=False)
        stack.up("--scale", "worker=1")


def _everything(stack: Stack) -> dict[int, tuple[str, str, str | None, float | None]]:
    """Every submission of every phase with its team, content hash, verdict and score."""
    organizer = stack.tokens["organizer"]
    out = {}
    with stack.http(organizer) as client:
        for phase_id in stack.phase_ids(organizer).values():
            listing = client.get(f"/api/v1/phases/{phase_id}/submissions")
            for item in listing.raise_for_status().json()["items"]:
                out[item["id"]] = (item["team"], item["sha256"], item["verdict"], item["score"])
    return out


def test_down_and_up_keeps_every_submission_and_score(stack: Stack) -> None:
    phases = stack.phase_ids(stack.tokens["organizer"])
    boards = [key for key in phases if key[1] == "validation"]  # the public leaderboards

    def everything() -> dict[int, tuple[str, str, str | None, float | None]]:
        return _everything(stack)

    def pages() -> dict[tuple[str, str], str]:
        with stack.http() as client:
            return {
                (track, phase): client.get(f"/c/lbd2021/tracks/{track}/phases/{phase}")
                .raise_for_status()
                .text
                for track, phase in boards
            }

    before, pages_before = everything(), pages()
    assert before, "the earlier tests left no submissions to compare"
    assert all(score is not None for *_, score in before.values())
    stack.run("down", "--timeout", "20")
    assert stack.container_ids("api") == []
    stack.up()
    assert everything() == before
    pages_after = pages()
    for key in boards:
        teams = {team for team, *_ in before.values()}
        shown = {team for team in teams if team in pages_before[key]}
        assert shown == {team for team in teams if team in pages_after[key]}, key


def test_backup_and_restore_as_the_operations_guide_says(stack: Stack) -> None:
    """docs/operations.md "Backup and restore", command for command, into emptied volumes."""
    before = _everything(stack)
    assert before
    dump = stack.run_bytes(
        "exec", "-T", "postgres", "pg_dump", "-U", "lbd", "-d", "lbd", "--format=custom"
    )
    assert dump.startswith(b"PGDMP")
    stack.run("down", "-v", "--timeout", "20")
    stack.run("up", "-d", "--wait", "postgres", timeout=300)
    stack.run_bytes(
        "exec", "-T", "postgres", "pg_restore", "-U", "lbd", "-d", "lbd", "--clean",
        "--if-exists", "--no-owner", stdin=dump,
    )  # fmt: skip
    stack.up()
    assert "shown only this once" not in stack.logs("api")  # the organizer came back with it
    assert _everything(stack) == before
    # and the restored stack still evaluates: the restored submission bytes are all it needs
    token = stack.tokens["alpha"]
    phase = stack.phase_ids(stack.tokens["organizer"])["chem", "final"]
    again = stack.upload(token, phase, AJOO.name, AJOO.read_bytes())
    assert _scored(stack.wait_done(stack.tokens["organizer"], again["id"], timeout=300))
