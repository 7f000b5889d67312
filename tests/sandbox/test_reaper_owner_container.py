"""A controller container whose owning worker container is gone (compose: a killed worker) is reaped
by any other worker on the engine, even though its host and pid labels belong to another machine."""

from __future__ import annotations

import contextlib
import secrets
import time
from typing import Any

import pytest
from sandbox_testkit import sandbox_containers

from sandbox.images import PROFILES
from sandbox.runners.labels import (
    LABEL_DEADLINE,
    LABEL_HOST,
    LABEL_OWNER,
    LABEL_OWNER_CONTAINER,
    LABEL_RUN,
    LABEL_SANDBOX,
    container_incarnation,
    own_container_id,
)
from sandbox.runners.reaper import Reaper, is_orphan
from sandbox.runners.workdir import DEFAULT_TMPFS_ROOT

CID = "ab" * 32
MOUNTINFO = (
    "1290 1271 0:151 / / rw,relatime master:398 - overlay overlay rw\n"
    f"1301 1290 254:1 /var/lib/docker/containers/{CID}/hostname /etc/hostname rw - ext4 /dev/vda rw\n"
)


def test_own_container_id_is_read_from_the_docker_bind_mounts() -> None:
    assert own_container_id(MOUNTINFO) == CID
    assert own_container_id("1 0 0:1 / / rw - ext4 /dev/vda rw\n") is None


def labels(owner_container: str | None, *, deadline: float) -> dict[str, str]:
    out = {
        LABEL_HOST: "some-other-host",
        LABEL_OWNER: "1:1",
        LABEL_DEADLINE: f"{deadline:.0f}",
    }
    if owner_container is not None:
        out[LABEL_OWNER_CONTAINER] = owner_container
    return out


def test_owner_container_decides_for_containers_of_other_hosts() -> None:
    now = time.time()
    later = now + 600
    running = {CID: f"{CID}@2026-12-12T10:00:00Z"}
    lookup = running.get
    same = labels(f"{CID}@2026-12-12T10:00:00Z", deadline=later)
    restarted = labels(f"{CID}@2026-12-12T09:00:00Z", deadline=later)
    gone = labels(f"{'cd' * 32}@2026-12-12T10:00:00Z", deadline=later)
    assert not is_orphan(same, now=now, host="me", incarnation=lookup)
    assert is_orphan(restarted, now=now, host="me", incarnation=lookup)
    assert is_orphan(gone, now=now, host="me", incarnation=lookup)
    # without the label, another host's container is judged by its deadline only
    assert not is_orphan(labels(None, deadline=later), now=now, host="me", incarnation=lookup)
    assert is_orphan(labels(None, deadline=now - 1), now=now, host="me", incarnation=lookup)


@pytest.mark.docker
def test_reaper_removes_controllers_of_a_stopped_worker_container(docker_client: Any) -> None:
    image = PROFILES["current"].tag
    run = secrets.token_hex(6)
    sleep = ["python3", "-c", "import time; time.sleep(600)"]
    worker = docker_client.containers.run(image, sleep, detach=True, network_mode="none")
    controller = None
    try:
        owner = container_incarnation(docker_client, worker.id)
        assert owner is not None
        assert owner.startswith(worker.id)
        controller = docker_client.containers.create(
            image,
            sleep,
            labels={
                LABEL_SANDBOX: "1",
                LABEL_RUN: run,
                **labels(owner, deadline=time.time() + 600),
            },
            network_mode="none",
        )
        reaper = Reaper(docker_client, DEFAULT_TMPFS_ROOT)
        reaper.reap_orphans()
        assert controller.id in set(sandbox_containers(run)), "live owner: must be kept"
        worker.kill()
        reaper.reap_orphans()
        assert controller.id not in set(sandbox_containers(run)), "dead owner: must be reaped"
    finally:
        for container in (worker, controller):
            if container is not None:
                with contextlib.suppress(Exception):
                    container.remove(force=True)
