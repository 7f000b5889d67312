"""Who may see what. Enforced where responses are built, for every endpoint (not only pages).

* A participant sees only its own team's submissions (others' are "not found").
* Scores, per-system results, messages, log tails and provenance of a phase are visible to
  participants only for the phase's official result set, and, for an ``on_publish`` phase
  (the final phase), only once that result set is published. Organizers see everything.
* The activity of a phase whose scores are hidden (how many evaluations are queued, running or
  finished, when a board changes) is hidden from the public too: the leaderboard JSON, the board
  page and its status, ``/metrics`` (see :func:`hidden_phase_ids`).
"""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.db.models import Phase, ResultSet, Visibility
from server.services.errors import NotFoundError


def official_result_set(session: Session, phase_id: int) -> ResultSet:
    rs = session.scalar(
        select(ResultSet).where(ResultSet.phase_id == phase_id, ResultSet.official.is_(True))
    )
    if rs is None:
        raise NotFoundError(f"phase {phase_id} has no official result set", code="no_result_set")
    return rs


def scores_visible(phase: Phase, result_set: ResultSet | None, *, organizer: bool) -> bool:
    if organizer:
        return True
    if result_set is None or not result_set.official or result_set.phase_id != phase.id:
        return False
    return phase.visibility is Visibility.PUBLIC or result_set.published


def can_see_submission(team_id: int, *, viewer_team_id: int | None, organizer: bool) -> bool:
    return organizer or (viewer_team_id is not None and viewer_team_id == team_id)


def hidden_phase_ids(session: Session) -> set[int]:
    """Phases whose scores participants cannot see now: ``on_publish`` phases whose official
    result set is not published (or that have none)."""
    rows = session.execute(
        select(Phase.id, Phase.visibility, ResultSet.published).outerjoin(
            ResultSet, (ResultSet.phase_id == Phase.id) & ResultSet.official.is_(True)
        )
    ).all()
    return {
        pid
        for pid, visibility, published in rows
        if Visibility(visibility) is not Visibility.PUBLIC and not published
    }
