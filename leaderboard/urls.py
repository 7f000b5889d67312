"""The pages' URL scheme, in one place.

Templates and the routes in ``server.web`` both use these functions, so a link on a page can never
point at a path no route serves (``tests/web`` checks every pattern against the router). They are
plain string functions rather than ``request.url_for`` because the leaderboard page builds 10,000
links per render.
"""

from __future__ import annotations

import re
from urllib.parse import quote as _quote
from urllib.parse import urlencode

__all__ = [
    "board",
    "board_status",
    "cancel_mine",
    "home",
    "me",
    "organizer",
    "organizer_status",
    "plot",
    "publish_confirmation",
    "result_set_action",
    "result_sets",
    "sign_in",
    "sign_out",
    "static",
    "submission",
    "submission_action",
    "submission_progress",
    "upload",
    "upload_chosen",
]

STATIC_PREFIX = "/static"
_UNRESERVED = re.compile(r"[A-Za-z0-9_.~-]+")


def quote(segment: str, safe: str = "") -> str:
    """Percent-encode one path segment; the common all-unreserved case skips urllib (10k links)."""
    if _UNRESERVED.fullmatch(segment):
        return segment
    return _quote(segment, safe=safe)


def home() -> str:
    return "/"


def board(track: str, phase: str, query: str = "") -> str:
    path = f"/tracks/{quote(track, safe='')}/phases/{quote(phase, safe='')}"
    return f"{path}?{urlencode({'q': query})}" if query else path


def board_status(track: str, phase: str) -> str:
    """JSON the leaderboard page polls while evaluations run."""
    return f"{board(track, phase)}/status.json"


def submission(submission_id: int | str) -> str:
    return f"/submissions/{quote(str(submission_id), safe='')}"


def submission_progress(submission_id: int | str) -> str:
    """JSON the submission page polls while its evaluation runs."""
    return f"{submission(submission_id)}/progress.json"


def plot(submission_id: int | str, kind: str, fmt: str = "png", item: str | None = None) -> str:
    """One plot image of a submission's result; ``item`` picks a trajectory or an instance."""
    url = f"{submission(submission_id)}/plots/{quote(kind, safe='')}.{fmt}"
    return f"{url}?{urlencode({'item': item})}" if item is not None else url


def sign_in() -> str:
    return "/sign-in"


def sign_out() -> str:
    return "/sign-out"


def me() -> str:
    return "/me"


def upload(track: str, phase: str) -> str:
    return f"/me/tracks/{quote(track, safe='')}/phases/{quote(phase, safe='')}/submissions"


def upload_chosen() -> str:
    """POST target of /me's upload form (the phase is a field: ``track/phase``)."""
    return "/me/submissions"


def cancel_mine(submission_id: int | str) -> str:
    """POST: a team cancels its own waiting or running submission."""
    return f"/me/submissions/{quote(str(submission_id), safe='')}/cancel"


def organizer() -> str:
    return "/organizer"


def organizer_status() -> str:
    """JSON the organizer page polls."""
    return "/organizer/status.json"


def result_sets(track: str, phase: str) -> str:
    return f"/organizer/tracks/{quote(track, safe='')}/phases/{quote(phase, safe='')}/result-sets"


def result_set_action(track: str, phase: str, action: str) -> str:
    """POST target of an organizer action (``promote``, ``publish``) on a phase's result sets."""
    return f"{result_sets(track, phase)}/{quote(action, safe='')}"


def publish_confirmation(track: str, phase: str) -> str:
    """GET: what publishing a phase shows, with the button that does it."""
    return result_set_action(track, phase, "publish")


def submission_action(submission_id: int | str, action: str) -> str:
    """POST target of an organizer action (``cancel``, ``disqualify``, ``rerun``) on a submission."""
    return f"/organizer/submissions/{quote(str(submission_id), safe='')}/{quote(action, safe='')}"


def static(name: str, version: str = "") -> str:
    url = f"{STATIC_PREFIX}/{quote(name, safe='')}"
    return f"{url}?v={version}" if version else url
