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
from pathlib import Path
from typing import Any, Literal

from sandbox.images import PROFILES, ProfileName
from sandbox.runners.base import Runner, RunnerError

log = logging.getLogger(__name__)

RunnerName = Literal["auto", "docker", "local"]
RUNNER_NAMES: tuple[RunnerName, ...] = ("auto", "docker", "local")


@dataclass(frozen=True)
class RunnerConfig:
    """Which backend, with which options; ``create`` builds it (in any process)."""

    name: Literal["docker", "local"]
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
    profile: ProfileName | None
    warnings: tuple[str, ...]


def choose_runner(
    requested: str,
    profile: ProfileName,
    *,
    images: Mapping[ProfileName, str] | None = None,
    local_options: Mapping[str, Any] | None = None,
    docker_options: Mapping[str, Any] | None = None,
) -> RunnerChoice:
    """Resolve ``requested`` (auto, docker, local) and the submission's image profile.

    Raises :class:`RunnerError` when docker is forced but unusable (no engine, no image).
    """
    if requested not in RUNNER_NAMES:
        raise ValueError(f"unknown runner {requested!r}: expected one of {RUNNER_NAMES}")
    tags = {name: p.tag for name, p in PROFILES.items()}
    if images:
        tags.update(images)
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
    chosen: ProfileName = profile
    try:
        if image_id(client, tags[profile]) is None and profile != "current":
            warnings.append(
                f"the {profile} runner image ({tags[profile]}) is not built on this worker; "
                f"using {tags['current']} (build it with `lbd runner build --profile {profile}`)"
            )
            chosen = "current"
        present = image_id(client, tags[chosen]) is not None
    finally:
        client.close()
    if not present:
        message = f"the runner image {tags[chosen]} is missing (build it with `lbd runner build`)"
        if requested == "docker":
            raise RunnerError(message)
        return _fallback(local, message)
    config = RunnerConfig("docker", dict(docker_options or {}))
    return RunnerChoice(config, tags[chosen], chosen, tuple(warnings))


def _fallback(local: RunnerChoice, why: str) -> RunnerChoice:
    message = f"falling back to the local runner, which does NOT isolate the controller: {why}"
    log.warning("%s", message)
    return RunnerChoice(local.config, None, None, (message,))


def bundle_paths_to_hide(bundle_root: Path) -> tuple[Path, ...]:
    """What a local bubblewrap sandbox hides: the bundle with the hidden targets and baselines."""
    return (bundle_root,)
