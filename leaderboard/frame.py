"""What every page shows around its content: the site name, the boards menu and who is signed in."""

from __future__ import annotations

from dataclasses import dataclass, field

from leaderboard.board import PhaseTab

__all__ = ["Frame", "Viewer"]


@dataclass(frozen=True)
class Viewer:
    """The signed-in user as the pages need them (never their token)."""

    name: str
    team: str | None
    role: str  # "participant" | "organizer"

    @property
    def is_organizer(self) -> bool:
        return self.role == "organizer"


@dataclass(frozen=True)
class Frame:
    """Page chrome. ``csrf`` is the form token of the signed-in session (empty when signed out).

    ``notice`` is information the server adds to a page; ``message`` the outcome of the viewer's
    last action (shown once), an error when ``message_is_error``.
    """

    site: str = "lbd-eval"
    competition: str = ""
    competition_url: str = ""  # its overview; the boards menu holds its phases
    viewer: Viewer | None = None
    boards: tuple[PhaseTab, ...] = field(default_factory=tuple)
    csrf: str = ""
    notice: str = ""
    message: str = ""
    message_is_error: bool = False
