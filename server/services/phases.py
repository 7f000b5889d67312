"""Looking up and configuring phases (organizers change windows, visibility, quota, rules)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import bindparam, select
from sqlalchemy.orm import Session, joinedload

from sandbox.budgets import Budgets
from server.db.models import Competition, Phase, Track
from server.services import audit
from server.services.audit import Actor
from server.services.errors import ConflictError, NotFoundError
from server.services.jsonsafe import json_safe

#: what a phase's ``limits`` may set
LIMIT_KEYS = frozenset({"max_upload_bytes"})


#: a phase with its track and competition, built once (every upload and phase request runs it)
_PHASE = (
    select(Phase)
    .options(joinedload(Phase.track).joinedload(Track.competition))
    .where(Phase.id == bindparam("phase_id"))
)


def get_phase(session: Session, phase_id: int) -> Phase:
    phase = session.scalar(_PHASE, {"phase_id": phase_id})
    if phase is None:
        raise NotFoundError(f"no phase {phase_id}", code="phase_not_found")
    return phase


def find_phase(session: Session, competition: str, track: str, phase: str) -> Phase:
    found = session.scalar(
        select(Phase)
        .join(Track, Phase.track_id == Track.id)
        .join(Competition, Track.competition_id == Competition.id)
        .options(joinedload(Phase.track).joinedload(Track.competition))
        .where(Competition.slug == competition, Track.name == track, Phase.name == phase)
    )
    if found is None:
        raise NotFoundError(f"no phase {competition}/{track}/{phase}", code="phase_not_found")
    return found


def is_open(phase: Phase, now: datetime) -> bool:
    return (phase.opens_at is None or phase.opens_at <= now) and (
        phase.closes_at is None or now < phase.closes_at
    )


def check_open(phase: Phase, now: datetime) -> None:
    if phase.opens_at is not None and now < phase.opens_at:
        raise ConflictError(
            f"the phase opens at {phase.opens_at.isoformat()}",
            code="phase_not_open",
            opens_at=phase.opens_at,
        )
    if phase.closes_at is not None and now >= phase.closes_at:
        raise ConflictError(
            f"the phase closed at {phase.closes_at.isoformat()}",
            code="phase_closed",
            closes_at=phase.closes_at,
        )


def check_budgets(track: str, budgets: dict[str, Any]) -> dict[str, Any]:
    """``budgets`` validated for ``track`` (ROBO: the fields of :class:`sandbox.budgets.Budgets`)."""
    if track != "robo":
        if budgets:
            raise ConflictError("only ROBO phases have compute budgets", code="budgets_invalid")
        return {}
    try:
        return Budgets(**budgets).as_dict()
    except (TypeError, ValueError) as exc:
        raise ConflictError(f"invalid budgets: {exc}", code="budgets_invalid") from None


def check_limits(limits: dict[str, Any]) -> dict[str, Any]:
    unknown = set(limits) - LIMIT_KEYS
    if unknown:
        raise ConflictError(f"unknown limits {sorted(unknown)}", code="limits_invalid")
    for key, value in limits.items():
        if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
            raise ConflictError(f"limit {key} must be a positive integer", code="limits_invalid")
    return dict(limits)


def update_phase(session: Session, phase: Phase, changes: dict[str, Any], actor: Actor) -> Phase:
    """Apply organizer ``changes`` (field names validated by the API) and audit the old values.

    ``budgets`` and ``limits`` are merged into the current ones and checked.
    """
    if "budgets" in changes:
        changes["budgets"] = check_budgets(
            phase.track.name, {**phase.budgets, **changes["budgets"]}
        )
    if "limits" in changes:
        changes["limits"] = check_limits({**phase.limits, **changes["limits"]})
    before = {k: getattr(phase, k) for k in changes}
    for key, value in changes.items():
        setattr(phase, key, value)
    if phase.opens_at and phase.closes_at and phase.closes_at <= phase.opens_at:
        raise ConflictError("closes_at must be after opens_at", code="phase_window_invalid")
    audit.record(
        session,
        actor,
        "phase.updated",
        f"phase:{phase.id}",
        before=json_safe(before),
        after=json_safe(changes),
    )
    return phase
