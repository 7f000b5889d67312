"""The verdict of an evaluation: what a participant is told happened to their submission.

A verdict is data, not an HTTP error. Only ``platform_error`` is the platform's fault: it is retried
and its quota refunded; every other verdict is final for that evaluation.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["VERDICT_HELP", "Verdict"]


class Verdict(StrEnum):
    SCORED = "scored"
    INVALID_SUBMISSION = "invalid_submission"
    RUNTIME_ERROR = "runtime_error"
    TIMEOUT = "timeout"
    MEMORY_LIMIT = "memory_limit"
    PROTOCOL_ERROR = "protocol_error"
    SIMULATION_DIVERGED = "simulation_diverged"
    PLATFORM_ERROR = "platform_error"

    @property
    def is_platform_fault(self) -> bool:
        """Whether the platform, not the participant, is to blame (retry, refund quota)."""
        return self is Verdict.PLATFORM_ERROR


VERDICT_HELP: dict[Verdict, str] = {
    Verdict.SCORED: "The submission ran to the end and was scored.",
    Verdict.INVALID_SUBMISSION: "The upload breaks a rule (format, layout, unknown image); nothing ran.",
    Verdict.RUNTIME_ERROR: "The controller crashed, exited or could not start.",
    Verdict.TIMEOUT: "The controller exceeded a compute budget (first answer, per step, trajectory, total).",
    Verdict.MEMORY_LIMIT: "The controller was killed for exceeding its memory limit.",
    Verdict.PROTOCOL_ERROR: "The controller answered something that is not a list of p finite numbers.",
    Verdict.SIMULATION_DIVERGED: "The simulation produced non-finite values, or needed more work than its bounds allow, under the submitted controls.",
    Verdict.PLATFORM_ERROR: "The evaluation failed for a reason on our side; it is retried and costs no quota.",
}
