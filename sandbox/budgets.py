"""Per-phase compute budgets for a ROBO evaluation (DESIGN.md "Sandbox", SPEC.md 2.9).

Only time spent waiting for the controller's replies counts against a budget; simulation time does
not. The defaults are the 2021 harness's (``robo/harness.json`` of the bundle): the first answer of
a trajectory within 16 s (the controller's constructor runs then), every later answer within
80 ms, 32 s per trajectory, 32 s x trajectories in total.

What a miss means differs from 2021 on purpose. In 2021 any miss aborted the whole evaluation,
with a per-request alarm of ``1.1 * 0.08 * (200 - k)`` s at step ``k`` (generous early, tight at the
end). Here a late answer means zero control for that step, recorded (step, how late), and only
``max_consecutive_late`` misses in a row, or an exhausted trajectory or total budget, end the
evaluation with ``timeout``. ``strict_2021=True`` reproduces the reference: its alarms, and an abort
on the first miss.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from simulators.bundle import RoboTrack


@dataclass(frozen=True)
class Budgets:
    """Time limits of one phase's evaluation, in seconds of wall-clock waiting for replies."""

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

    def __post_init__(self) -> None:
        for name in ("startup_s", "first_answer_s", "step_answer_s", "per_trajectory_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"budget {name} must be a positive number of seconds, got {value}")
        if self.total_s is not None and not self.total_s > 0:
            raise ValueError(f"budget total_s must be positive, got {self.total_s}")
        if self.max_consecutive_late < 1:
            raise ValueError("max_consecutive_late must be at least 1")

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

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
