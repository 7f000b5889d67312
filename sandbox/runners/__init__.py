"""Runner backends behind one interface (:class:`~sandbox.runners.base.Runner`): docker and local.

:func:`choose_runner` implements ``--runner auto|docker|local``: ``auto`` is docker whenever an
engine answers and the runner image exists, otherwise local with a loud warning (local isolates
nothing). A :class:`RunnerConfig` is the picklable recipe a job's worker process uses to build its
own runner.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from sandbox.images import PROFILES
from sandbox.runners.base import Runner, RunnerError
from sandbox.runners.names import REQUESTED_RUNNERS, RunnerName

__all__ = ["RunnerChoice", "RunnerConfig", "choose_runner"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunnerConfig:
    """Which backend, with which options; ``create`` builds it (in any process)."""

    name: RunnerName
    options: Mapping[str, Any] = field(default_factory=dict)

    def create(self, *, reap: bool = True) -> Runner:
        if self.name == "docker":
            from sandbox.runners.docker import DockerRunner

            return DockerRunner(reap=reap, **self.options)
        from sandbox.runners.local import LocalRunner

        return LocalRunner(**self.options)


@dataclass(frozen=True)
class RunnerChoice:
    config: RunnerConfig
    image: str | None  # the docker image reference, for the docker runner
    profile: str | None
    warnings: tuple[str, ...]


def choose_runner(
    requested: str,
    profile: str,
    *,
    images: Mapping[str, str] | None = None,
    digests: Mapping[str, str] | None = None,
    local_options: Mapping[str, Any] | None = None,
    docker_options: Mapping[str, Any] | None = None,
) -> RunnerChoice:
    """Resolve ``requested`` (auto, docker, local) and the submission's image profile.

    ``images``: profile -> image tag, beside the built profiles' (imported images);
    ``digests``: profile -> the image id it must have (an imported image the organizer vetted).
    Raises :class:`RunnerError` when docker is forced but unusable (no engine, no image) and
    when a profile's image is missing or not the vetted one (only the 2021 profile falls back,
    to current: the same runtime).
    """
    if requested not in REQUESTED_RUNNERS:
        raise ValueError(f"unknown runner {requested!r}: expected one of {REQUESTED_RUNNERS}")
    tags: dict[str, str] = {name: p.tag for name, p in PROFILES.items()}
    if images:
        tags.update(images)
    if profile not in tags:
        raise RunnerError(f"no runner image is known for the profile {profile!r}")
    local = RunnerChoice(RunnerConfig("local", dict(local_options or {})), None, None, ())
    if requested == "local":
        return local
    from sandbox.runners.docker import docker_client, image_id

    try:
        client = docker_client(timeout=10)
    except RunnerError as exc:
        if requested == "docker":
            raise
        return _fallback(local, f"no Docker engine answers ({exc})")
    warnings: list[str] = []
    chosen = profile
    try:
        found = image_id(client, tags[profile])
        if found is None and profile == "2021":
            warnings.append(
                f"the {profile} runner image ({tags[profile]}) is not built on this worker; "
                f"using {tags['current']} (build it with `lbd runner build --profile {profile}`)"
            )
            chosen = "current"
            found = image_id(client, tags[chosen])
    finally:
        client.close()
    expected = (digests or {}).get(chosen)
    if found is not None and expected is not None and found != expected:
        raise RunnerError(
            f"the image {tags[chosen]} is {found}, not the vetted {expected}: import it again "
            "on this worker (`lbd runner import`)"
        )
    if found is None:
        how = (
            f"`lbd runner build --profile {chosen}`"
            if chosen in PROFILES
            else "`lbd runner import` on this worker"
        )
        message = f"the runner image {tags[chosen]} is missing (build it with {how})"
        if requested == "docker" or chosen not in ("current", "2021"):
            raise RunnerError(message)
        return _fallback(local, message)
    config = RunnerConfig("docker", dict(docker_options or {}))
    return RunnerChoice(config, tags[chosen], chosen, tuple(warnings))


def _fallback(local: RunnerChoice, why: str) -> RunnerChoice:
    message = f"falling back to the local runner, which does NOT isolate the controller: {why}"
    log.warning("%s", message)
    return RunnerChoice(local.config, None, None, (message,))
