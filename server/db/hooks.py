"""Run code after a transaction commits (e.g. dispatch an evaluation only once its row exists).

Work registered with :func:`after_commit` runs when the session commits and is dropped when it
rolls back, so a failed request never dispatches an evaluation that was not stored.
"""

from __future__ import annotations

from collections.abc import Callable

from sqlalchemy import event
from sqlalchemy.orm import Session, sessionmaker

_KEY = "lbd_after_commit"


def after_commit(session: Session, action: Callable[[], None]) -> None:
    """Call ``action`` once the current transaction of ``session`` has committed."""
    session.info.setdefault(_KEY, []).append(action)


def install(factory: sessionmaker[Session]) -> None:
    """Wire the after-commit hooks into sessions made by ``factory``."""

    @event.listens_for(factory, "after_commit")
    def _run(session: Session) -> None:
        actions = session.info.pop(_KEY, [])
        for action in actions:
            action()

    @event.listens_for(factory, "after_rollback")
    def _drop(session: Session) -> None:
        session.info.pop(_KEY, None)
