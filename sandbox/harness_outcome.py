"""What a run of the episode harness reports: each trajectory's run with its timing, the late
steps, the failure that ended it (verdict, rule, where), per job and for the whole evaluation."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sandbox import timing
from sandbox.runners.base import ExitInfo
from sandbox.verdicts import Verdict
from simulators.bundle import FloatArray
from simulators.robo.loss import TrajectoryResult

__all__ = [
    "HarnessError",
    "HarnessFailure",
    "HarnessOutcome",
    "JobOutcome",
    "LateStep",
    "TrajectoryRun",
]


@dataclass(frozen=True)
class LateStep:
    """A step whose answer missed its budget: zero control was applied instead."""

    step: int
    budget_s: float
    #: when the discarded answer arrived (seconds after the request); None if it never came
    answered_after_s: float | None = None
    #: CPU seconds the controller used for this step (while we waited, and since its previous
    #: answer): near ``own_s`` means it was computing, near 0 that it slept (None: not measured)
    controller_cpu_s: float | None = None
    #: the controller's own time charged for the step, and the platform time not charged
    own_s: float | None = None
    platform_s: float | None = None
    #: ``cpu``, ``wait`` or ``platform`` (:func:`sandbox.timing.late_cause`)
    cause: str = "wait"

    def as_dict(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "budget_s": self.budget_s,
            "answered_after_s": self.answered_after_s,
            "controller_cpu_s": self.controller_cpu_s,
            "own_s": self.own_s,
            "platform_s": self.platform_s,
            "cause": self.cause,
        }


@dataclass
class TrajectoryRun:
    """One trajectory's result with its timings.

    Per-step arrays (seconds, one entry per step): ``wait_s`` request sent -> answer received
    (or given up), ``own_s`` the controller's own time charged (what budgets count),
    ``platform_s`` the platform's share of the wait (not charged), ``cpu_s`` the controller's
    CPU time in it, ``step_s`` the whole step (encode, round trip, decode, simulation)."""

    result: TrajectoryResult
    job: int
    answer_seconds: float  # wall time spent waiting for answers (2021's Controller-Runtime)
    wall_seconds: float
    late_steps: list[LateStep]
    wait_s: FloatArray
    step_s: FloatArray
    cpu_seconds: float | None  # the controller's CPU time during this trajectory
    own_s: FloatArray
    platform_s: FloatArray
    #: per step, the controller's CPU time (while we waited, and since its previous answer);
    #: NaN where the runner cannot measure it
    cpu_s: FloatArray
    #: attempts stalled by the platform past the backstop before this one (rerun from the start)
    reruns: list[dict[str, Any]] = field(default_factory=list)
    core: int | None = None  # the reserved core it ran on

    @property
    def file(self) -> str:
        return self.result.file

    @property
    def own_seconds(self) -> float:
        return float(math.fsum(self.own_s))

    @property
    def platform_seconds(self) -> float:
        return float(math.fsum(self.platform_s))

    def timings(self) -> dict[str, Any]:
        """Scalar timings for provenance (per-step arrays summarised: p50, p99, max)."""
        return {
            "trajectory": self.file,
            "job": self.job,
            "core": self.core,
            "answer_seconds": self.answer_seconds,
            "own_seconds": self.own_seconds,
            "platform_seconds": self.platform_seconds,
            "wall_seconds": self.wall_seconds,
            "controller_cpu_seconds": self.cpu_seconds,
            "late_steps": [late.as_dict() for late in self.late_steps],
            **timing.summarise(self.own_s, self.platform_s, (x.cause for x in self.late_steps)),
            "reruns": list(self.reruns),
            "step_ms_p50": float(np.percentile(self.step_s, 50) * 1e3),
            "step_ms_max": float(self.step_s.max() * 1e3),
            "answer_ms_p50": float(np.percentile(self.wait_s, 50) * 1e3),
            "answer_ms_max": float(self.wait_s.max() * 1e3),
        }


@dataclass(frozen=True)
class HarnessFailure:
    """Why an evaluation ended without a score, and where.

    ``late_steps``: the missed answers of the trajectory in progress (a timeout's evidence, with
    the controller's CPU time during each wait, so that a stalled machine can be told from a
    controller that was computing)."""

    verdict: Verdict
    rule: str
    message: str
    trajectory: str | None = None
    step: int | None = None
    late_steps: tuple[LateStep, ...] = ()

    def describe(self) -> str:
        where = []
        if self.trajectory is not None:
            where.append(f"trajectory {self.trajectory}")
        if self.step is not None:
            where.append(f"step {self.step}")
        return self.message + (f" ({', '.join(where)})" if where else "")


class HarnessError(Exception):
    def __init__(self, failure: HarnessFailure) -> None:
        self.failure = failure
        super().__init__(failure.describe())


@dataclass
class JobOutcome:
    """What one controller did: its trajectories, or how it failed, and its output."""

    job: int
    runs: list[TrajectoryRun] = field(default_factory=list)
    failure: HarnessFailure | None = None
    log_tail: str = ""
    log_bytes: int = 0
    cpu_seconds: float | None = None
    exit: ExitInfo | None = None
    startup_seconds: float | None = None
    #: the reserved core it ran on, how long it waited for it, the harness's priority
    core: int | None = None
    core_wait_s: float = 0.0
    harness_priority: str | None = None


@dataclass
class HarnessOutcome:
    runs: list[TrajectoryRun]  # sorted by trajectory file
    failure: HarnessFailure | None
    jobs: list[JobOutcome]

    @property
    def late_steps(self) -> int:
        return sum(len(run.late_steps) for run in self.runs)
