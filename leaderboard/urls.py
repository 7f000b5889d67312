"""The pages' URL scheme, in one place.

Every competition's pages live under ``/c/{slug}/`` (its overview, its boards, its organizer pages);
submissions keep one global address (``/submissions/{id}``: ids are global), and so do the pages
of a person or of the whole server (``/``, ``/me``, ``/organizer``). The URLs of the days of one
competition per server (``LEGACY_PATTERNS``) answer with a 308 to the first competition's page.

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
    "LEGACY_PATTERNS",
    "board",
    "board_status",
    "cancel_mine",
    "competition",
    "competition_organizer",
    "home",
    "legacy_target",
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


def competition(slug: str) -> str:
    """A competition's overview."""
    return f"/c/{quote(slug, safe='')}/"


def board(slug: str, track: str, phase: str, query: str = "") -> str:
    path = (
        f"/c/{quote(slug, safe='')}/tracks/{quote(track, safe='')}/phases/{quote(phase, safe='')}"
    )
    return f"{path}?{urlencode({'q': query})}" if query else path


def board_status(slug: str, track: str, phase: str) -> str:
    """JSON the leaderboard page polls while evaluations run."""
    return f"{board(slug, track, phase)}/status.json"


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


def upload(phase_id: int | str) -> str:
    """POST: an upload to one phase, by its id (ids are global, as in the API)."""
    return f"/me/phases/{quote(str(phase_id), safe='')}/submissions"


def upload_chosen() -> str:
    """POST target of /me's upload form (the phase is a field: its id)."""
    return "/me/submissions"


def cancel_mine(submission_id: int | str) -> str:
    """POST: a team cancels its own waiting or running submission."""
    return f"/me/submissions/{quote(str(submission_id), safe='')}/cancel"


def organizer() -> str:
    return "/organizer"


def organizer_status() -> str:
    """JSON the organizer page polls."""
    return "/organizer/status.json"


def competition_organizer(slug: str) -> str:
    """A competition's organizer page: its queue and its phases' result sets."""
    return f"/c/{quote(slug, safe='')}/organizer"


def result_sets(slug: str, track: str, phase: str) -> str:
    return (
        f"{competition_organizer(slug)}/tracks/{quote(track, safe='')}"
        f"/phases/{quote(phase, safe='')}/result-sets"
    )


def result_set_action(slug: str, track: str, phase: str, action: str) -> str:
    """POST target of an organizer action (``promote``, ``publish``) on a phase's result sets."""
    return f"{result_sets(slug, track, phase)}/{quote(action, safe='')}"


def publish_confirmation(slug: str, track: str, phase: str) -> str:
    """GET: what publishing a phase shows, with the button that does it."""
    return result_set_action(slug, track, phase, "publish")


def submission_action(submission_id: int | str, action: str) -> str:
    """POST target of an organizer action (``cancel``, ``disqualify``, ``rerun``) on a submission."""
    return f"/organizer/submissions/{quote(str(submission_id), safe='')}/{quote(action, safe='')}"


def static(name: str, version: str = "") -> str:
    url = f"{STATIC_PREFIX}/{quote(name, safe='')}"
    return f"{url}?v={version}" if version else url


#: The paths of one competition per server (route patterns), answered with a 308 to the same page
#: of the first competition: ``/c/{slug}`` put in front of the path.
LEGACY_PATTERNS = (
    "/tracks/{track}/phases/{phase}",
    "/tracks/{track}/phases/{phase}/status.json",
    "/organizer/tracks/{track}/phases/{phase}/result-sets",
    "/organizer/tracks/{track}/phases/{phase}/result-sets/{action}",
)


def legacy_target(slug: str, path: str) -> str:
    """Where an old path (one of ``LEGACY_PATTERNS``) lives now, for the competition ``slug``."""
    if path.startswith("/organizer/"):
        return competition_organizer(slug) + path[len("/organizer") :]
    return f"/c/{quote(slug, safe='')}{path}"
