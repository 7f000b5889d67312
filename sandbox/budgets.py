"""Per-phase compute budgets for a ROBO evaluation (DESIGN.md "Sandbox", SPEC.md 2.9).

Budgets count the controller's **own time** (:mod:`sandbox.timing`): the CPU time of its
processes plus time it chose to wait, not time the machine kept it from running, and not the
simulation's time. The defaults are the 2021 harness's (``robo/harness.json`` of the bundle): the
first answer of a trajectory within 16 s (the controller's constructor runs then), every later
answer within 80 ms, 32 s per trajectory, 32 s x trajectories in total.

Platform time never becomes zero control or a ``timeout``: the harness waits for the real answer
(the simulation does not advance without it) up to a wall-clock backstop of ``backstop_factor``
times the answer's budget. Past it with the controller still within its budget, the trajectory
is rerun from its start, at most ``max_reruns`` times, and then the evaluation ends
``platform_error`` (requeued and refunded like every platform fault).

What a miss means differs from 2021 on purpose. In 2021 any miss aborted the whole evaluation,
with a per-request alarm of ``1.1 * 0.08 * (200 - k)`` s at step ``k`` (generous early, tight at the
end). Here a late answer means zero control for that step, recorded (step, how late), and only
``max_consecutive_late`` misses in a row, or an exhausted trajectory or total budget, end the
evaluation with ``timeout``. ``strict_2021=True`` reproduces the reference: its alarms, on the wall
clock as in 2021 (platform time counts), and an abort on the first miss.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from simulators.bundle import RoboTrack

__all__ = ["Budgets"]


@dataclass(frozen=True)
class Budgets:
    """Time limits of one phase's evaluation, in seconds of the controller's own time (of the
    wall clock with ``strict_2021``)."""

    #: from container start until the controller has bound its socket
    startup_s: float = 30.0
    first_answer_s: float = 16.0
    step_answer_s: float = 0.08
    per_trajectory_s: float = 32.0
    #: ``None``: ``per_trajectory_s`` times the number of trajectories (the 2021 rule)
    total_s: float | None = None
    #: this many late answers in a row end the evaluation with ``timeout``
    max_consecutive_late: int = 10
    strict_2021: bool = False
    #: 2021 alarm at step k >= 1: ``strict_step_factor * step_answer_s * (steps - k)``
    strict_step_factor: float = 1.1
    #: 2021: no single request may take longer than this
    single_request_max_s: float = 32.0
    #: wall-clock backstop of an answer, in multiples of its budget (own-time rules only)
    backstop_factor: float = 10.0
    #: reruns of a trajectory the platform stalled past the backstop, before ``platform_error``
    max_reruns: int = 2

    def __post_init__(self) -> None:
        for name in ("startup_s", "first_answer_s", "step_answer_s", "per_trajectory_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"budget {name} must be a positive number of seconds, got {value}")
        if self.total_s is not None and not self.total_s > 0:
            raise ValueError(f"budget total_s must be positive, got {self.total_s}")
        if self.max_consecutive_late < 1:
            raise ValueError("max_consecutive_late must be at least 1")
        if not (math.isfinite(self.backstop_factor) and self.backstop_factor >= 1):
            raise ValueError(
                f"budget backstop_factor must be at least 1, got {self.backstop_factor}"
            )
        if self.max_reruns < 0:
            raise ValueError("budget max_reruns must not be negative")

    @classmethod
    def from_track(cls, track: RoboTrack, **overrides: Any) -> Budgets:
        """The 2021 defaults as the bundle records them, with ``overrides`` applied."""
        limits = track.limits
        base = cls(
            first_answer_s=limits.first_request_s,
            step_answer_s=limits.step_s,
            per_trajectory_s=limits.per_trajectory_s,
            strict_step_factor=limits.step_factor,
            single_request_max_s=limits.single_request_max_s,
        )
        return dataclasses.replace(base, **overrides) if overrides else base

    def replace(self, **changes: Any) -> Budgets:
        return dataclasses.replace(self, **changes)

    def total_for(self, n_trajectories: int) -> float:
        """The total budget of an evaluation of ``n_trajectories``."""
        return self.total_s if self.total_s is not None else self.per_trajectory_s * n_trajectories

    def answer_deadline(self, step: int, n_steps: int) -> float:
        """How long the answer to the request at ``step`` (0-based) may take."""
        if step == 0:
            limit = self.first_answer_s
        elif self.strict_2021:
            limit = self.strict_step_factor * self.step_answer_s * (n_steps - step)
        else:
            limit = self.step_answer_s
        return min(limit, self.single_request_max_s)

    def backstop(self, budget_s: float) -> float:
        """The wall-clock time after which an answer within ``budget_s`` of own time is a stall."""
        return self.backstop_factor * budget_s

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
