"""Errors and warnings about a participant's submission, with the rule broken and the place.

Every rejection a participant can see is a :class:`SubmissionError`: a stable machine-readable
``rule`` (used as the problem+json ``code`` by the API and in the test corpus), a human message, and
where it happened (file, row, column, trajectory, step) as far as it is known. Warnings
(:class:`SubmissionWarning`) are accepted deviations that change what is scored, such as clipped
values; they travel with the result.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

__all__ = ["Location", "SubmissionError", "SubmissionWarning"]


@dataclass(frozen=True)
class Location:
    """Where in a submission something was found; unset fields are unknown or not applicable.

    ``row`` is the 1-based line number in the file as a text editor shows it (the header is line 1).
    """

    file: str | None = None
    row: int | None = None
    column: str | None = None
    trajectory: str | None = None
    step: int | None = None

    def describe(self) -> str:
        parts = []
        if self.file is not None:
            parts.append(f"file {self.file}")
        if self.row is not None:
            parts.append(f"line {self.row}")
        if self.column is not None:
            parts.append(f"column {self.column}")
        if self.trajectory is not None:
            parts.append(f"trajectory {self.trajectory}")
        if self.step is not None:
            parts.append(f"step {self.step}")
        return ", ".join(parts)

    def as_dict(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if v is not None}


class SubmissionError(ValueError):
    """A submission breaks a rule; nothing of it is scored and it costs the participant nothing."""

    def __init__(self, rule: str, message: str, location: Location | None = None, **details: Any):
        self.rule = rule
        self.message = message
        self.location = location or Location()
        self.details = details
        where = self.location.describe()
        super().__init__(f"{rule}: {message}" + (f" ({where})" if where else ""))

    def as_dict(self) -> dict[str, Any]:
        return {
            "rule": self.rule,
            "message": self.message,
            "location": self.location.as_dict(),
            **({"details": self.details} if self.details else {}),
        }


@dataclass(frozen=True)
class SubmissionWarning:
    """Something accepted but changed before scoring (e.g. a clipped value); ``count`` occurrences."""

    rule: str
    message: str
    count: int = 1
    locations: tuple[Location, ...] = field(default_factory=tuple)

    def as_dict(self) -> dict[str, Any]:
        return {
            "rule": self.rule,
            "message": self.message,
            "count": self.count,
            "locations": [loc.as_dict() for loc in self.locations],
        }
