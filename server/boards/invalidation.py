"""The one rule that keeps cached boards true: a transaction that changes what a phase's boards
show advances that phase's board generation (:func:`server.boards.generation.bump`), once, just
before it commits.

What a board shows, and so what counts as a change:

* a submission of the phase: added, or its team, time, selection, cancellation or
  disqualification changed (counts, eligibility, the ``selected`` rule);
* an evaluation of the phase: added or removed, or its result set, submission, verdict, score or
  summary changed, or its state changed other than between ``queued`` and ``running`` (a claim
  or a requeue changes nothing a board shows; finishing or cancelling changes the pending count
  and the rows);
* a result set of the phase: added, or made official or (un)published;
* the phase itself: any setting.

ORM changes are found by a ``before_flush`` session event; a write made with a Core statement
(which the ORM does not see) says so with :func:`changed`. A ``before_commit`` event then flushes
and bumps every phase marked in the transaction, in phase order (two transactions never lock two
generations in opposite orders). The one write that is not a session's, the upload's
one-statement accept on the event loop's own connection
(``_ACCEPT_POSTGRES`` in :mod:`server.services.submissions`), bumps in its own statement.
"""

from __future__ import annotations

import itertools
from typing import Any

from sqlalchemy import event, inspect
from sqlalchemy.orm import Session

from server.boards.generation import bump
from server.db.models import ACTIVE_STATES, Evaluation, Phase, ResultSet, Submission

_KEY = "lbd_board_phases"

SHOWN: dict[type, frozenset[str]] = {
    Submission: frozenset(
        {"phase_id", "team_id", "created_at", "selected", "cancelled_at", "disqualified_at"}
    ),
    Evaluation: frozenset(
        {"phase_id", "result_set_id", "submission_id", "state", "verdict", "score", "summary"}
    ),
    ResultSet: frozenset({"phase_id", "official", "published"}),
}
"""Per model, the attributes a board shows (every column of a :class:`Phase` does)."""


def changed(session: Session, phase_id: int) -> None:
    """Say that the current transaction changes what ``phase_id``'s boards show (for writes made
    with Core statements; ORM changes are found by themselves)."""
    session.info.setdefault(_KEY, set()).add(phase_id)


def _phase_of(obj: object) -> int | None:
    if isinstance(obj, Phase):
        return obj.id
    if isinstance(obj, Submission | Evaluation | ResultSet):
        return obj.phase_id
    return None


def _shows_change(obj: object) -> bool:
    """Whether a modified, persistent ``obj`` changed something a board shows."""
    state = inspect(obj)
    names = SHOWN.get(type(obj))
    if names is None:  # a Phase: every column
        names = frozenset(state.mapper.column_attrs.keys())
    for name in names:
        history = state.attrs[name].history
        if not history.has_changes():
            continue
        if isinstance(obj, Evaluation) and name == "state":
            before, after = set(history.deleted), set(history.added)
            if before and before | after <= set(ACTIVE_STATES):  # queued <-> running
                continue
        return True
    return False


@event.listens_for(Session, "before_flush")
def _mark_flushed(session: Session, _context: Any, _instances: Any) -> None:
    for obj in itertools.chain(session.new, session.deleted):
        phase_id = _phase_of(obj)
        if phase_id is not None:
            changed(session, phase_id)
    for obj in session.dirty:
        phase_id = _phase_of(obj)
        if phase_id is not None and session.is_modified(obj) and _shows_change(obj):
            changed(session, phase_id)


@event.listens_for(Session, "before_commit")
def _bump_marked(session: Session) -> None:
    session.flush()  # the ORM changes still pending are marked too
    for phase_id in sorted(session.info.pop(_KEY, ())):
        bump(session, phase_id)


@event.listens_for(Session, "after_rollback")
def _forget(session: Session) -> None:
    session.info.pop(_KEY, None)
