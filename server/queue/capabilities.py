"""What a worker can evaluate here: CHEM always; ROBO only with an isolated runner (a Docker
engine that answers) or, when the organizer explicitly allowed it, the local runner (a plain
subprocess: no isolation). ROBO code never runs unisolated by accident."""

from __future__ import annotations

import functools
from dataclasses import dataclass

from server.evaluation.job import RunnerName
from server.settings import Settings
from simulators.names import TRACKS, TrackName


@functools.cache
def docker_engine_problem() -> str | None:
    """Why no Docker engine can be used from here, or None when one answers."""
    try:
        import docker

        client = docker.from_env(timeout=5)
        client.ping()
        client.close()
    except Exception as exc:
        return f"no Docker engine answers ({type(exc).__name__}: {exc})"
    return None


@functools.cache
def docker_runtime_problem(runtime: str) -> str | None:
    """Why the Docker engine cannot run controllers under ``runtime`` (e.g. runsc), or None."""
    from sandbox.runners.base import RunnerError
    from sandbox.runners.docker import docker_client, runtime_problem

    try:
        client = docker_client(timeout=5)
    except RunnerError as exc:
        return str(exc)
    try:
        return runtime_problem(client, runtime)
    finally:
        client.close()


def requested_tracks(setting: str) -> tuple[str, ...] | None:
    """The tracks a worker's ``--tracks``/``LBD_WORKER_TRACKS`` names, in order and without
    repeats, or None for ``auto`` (every track it can evaluate)."""
    if setting.strip().lower() in ("", "auto"):
        return None
    return tuple(dict.fromkeys(t.strip().lower() for t in setting.split(",") if t.strip()))


@dataclass(frozen=True)
class Capabilities:
    robo_runner: RunnerName | None
    robo_problem: str | None  # why ROBO is not evaluated (or not isolated) here

    @property
    def tracks(self) -> tuple[TrackName, ...]:
        return TRACKS if self.robo_runner is not None else ("chem",)

    @property
    def isolated(self) -> bool:
        return self.robo_runner == "docker"

    def as_dict(self) -> dict[str, object]:
        return {
            "tracks": list(self.tracks),
            "robo_runner": self.robo_runner,
            "robo_problem": self.robo_problem,
        }


def detect(settings: Settings, *, docker_problem: str | bool | None = True) -> Capabilities:
    """This machine's capabilities under ``settings`` (``docker_problem`` overrides detection)."""
    problem = docker_engine_problem() if docker_problem is True else docker_problem or None
    if problem is None and docker_problem is True and settings.robo_runtime:
        problem = docker_runtime_problem(settings.robo_runtime)  # never run without it
    wants = settings.runner
    if wants in ("auto", "docker") and problem is None:
        return Capabilities("docker", None)
    if wants in ("auto", "local") and settings.allow_local_runner:
        why = "the organizer allowed the local runner: ROBO controllers run WITHOUT isolation"
        return Capabilities("local", f"{problem}; {why}" if problem else why)
    if wants == "local":
        return Capabilities(
            None, "LBD_RUNNER=local needs LBD_ALLOW_LOCAL_RUNNER=true: ROBO is not evaluated"
        )
    return Capabilities(
        None,
        f"{problem}: ROBO submissions wait in the queue until a worker with Docker takes them "
        "(set LBD_ALLOW_LOCAL_RUNNER=true to run trusted code without isolation)",
    )
