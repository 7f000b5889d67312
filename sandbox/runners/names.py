"""The names of the runner backends, and of what ``--runner`` / ``LBD_RUNNER`` may ask for.

A worker runs controllers with one backend (:data:`RunnerName`); a request for ``auto``
(:data:`RequestedRunner`) is resolved to one of them by :func:`sandbox.runners.choose_runner` before anything runs.
"""

from __future__ import annotations

from typing import Literal

__all__ = ["REQUESTED_RUNNERS", "RUNNER_NAMES", "RequestedRunner", "RunnerName"]

RunnerName = Literal["docker", "local"]
RUNNER_NAMES: tuple[RunnerName, ...] = ("docker", "local")

RequestedRunner = Literal["auto", "docker", "local"]
REQUESTED_RUNNERS: tuple[RequestedRunner, ...] = ("auto", *RUNNER_NAMES)
