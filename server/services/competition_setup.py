"""Load a competition bundle into the database: the competition, its tracks and phases.

The bundle names the competition and says how its phases start out (``competition.json``; the 2021
bundle has none and gets :data:`simulators.bundle.DEFAULT_PHASES`). Idempotent: an existing
competition (same slug) is left as the organizers configured it; missing tracks or phases are
added. Every phase gets an initial official result set.

A server hosts every competition added to it (:func:`add_competition`: ``lbd competition add``,
``POST /api/v1/competitions``) beside the one ``lbd serve`` loads at start; each keeps the path
and checksum of its bundle, by which its uploads are scored.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from sandbox.budgets import Budgets
from sandbox.bundle_budgets import check_budgets
from server.db.models import (
    Competition,
    Counting,
    Phase,
    ResultSet,
    Track,
    Visibility,
)
from server.evaluation.bundles import cached_bundle
from server.services import audit
from server.services.audit import SYSTEM, Actor
from server.services.errors import ConflictError, InvalidBundleError
from simulators.bundle import Bundle
from simulators.bundle_verify import verify_bundle
from simulators.names import phase_selector

TRACK_TITLES = {
    "chem": "CHEM: controlling reaction networks",
    "robo": "ROBO: controlling robot arms",
}
UPLOAD_LIMITS = {"chem": 16 * 1024 * 1024, "robo": 64 * 1024 * 1024}


def robo_budgets(bundle: Bundle, phase: str) -> dict[str, Any]:
    """The 2021 harness budgets (SPEC.md 2.9) for a ROBO phase with the bundle's overrides
    (``competition.json`` ``budgets.robo``), as :class:`sandbox.budgets.Budgets` fields; the total
    is written out (2021: 32 s x the phase's trajectories = 7680 s)."""
    n = len(bundle.robo.trajectories_for(phase_selector(phase)))
    budgets = Budgets.from_track(bundle.robo, **bundle.competition.budgets.get("robo", {}))
    return budgets.replace(total_s=budgets.total_for(n)).as_dict()


def ensure_competition(session: Session, bundle: Bundle) -> Competition:
    """The competition of ``bundle``, created (with tracks, phases, result sets) if missing."""
    competition = session.scalar(select(Competition).where(Competition.slug == bundle.name))
    if competition is None:
        competition = Competition(
            slug=bundle.name,
            title=bundle.title,
            bundle_path=str(bundle.root),
            bundle_checksum=bundle.checksum,
        )
        session.add(competition)
        session.flush()
        audit.record(session, SYSTEM, "competition.created", f"competition:{competition.id}")
    elif competition.bundle_checksum != bundle.checksum or competition.bundle_path != str(
        bundle.root
    ):
        audit.record(
            session,
            SYSTEM,
            "competition.bundle_changed",
            f"competition:{competition.id}",
            old=competition.bundle_checksum,
            new=bundle.checksum,
        )
        competition.bundle_path = str(bundle.root)
        competition.bundle_checksum = bundle.checksum
    tracks = {t.name: t for t in competition.tracks}
    for track_name, title in TRACK_TITLES.items():
        track = tracks.get(track_name)
        if track is None:
            track = Track(competition=competition, name=track_name, title=title)
            session.add(track)
            session.flush()
        phases = {p.name: p for p in track.phases}
        for phase_name, spec in bundle.competition.phases.items():
            if phase_name in phases:
                continue
            phase = Phase(
                track=track,
                name=phase_name,
                title=spec.title,
                opens_at=spec.opens,
                closes_at=spec.closes,
                visibility=Visibility(spec.visibility),
                quota=spec.quota,
                counting_rule=Counting(spec.counting),
                budgets=robo_budgets(bundle, phase_name) if track_name == "robo" else {},
                limits={"max_upload_bytes": UPLOAD_LIMITS[track_name]},
            )
            session.add(phase)
            session.flush()
            session.add(ResultSet(phase_id=phase.id, name="initial", official=True))
            audit.record(
                session,
                SYSTEM,
                "phase.created",
                f"phase:{phase.id}",
                track=track_name,
                name=phase_name,
            )
    session.flush()
    return competition


def verified_bundle(path: str | Path) -> Bundle:
    """The bundle at ``path`` once it passes ``lbd bundle verify``'s every check.

    Raises :class:`InvalidBundleError` listing each problem as ``file: place: rule``, so that an
    organizer who adds a broken bundle learns all of what to fix at once, and nothing is loaded.
    """
    report = verify_bundle(path, extra=[check_budgets])
    if not report.ok:
        lines = report.lines()
        raise InvalidBundleError(
            f"the bundle at {path} has {len(lines)} problem(s): " + "; ".join(lines[:20]),
            problems=lines,
        )
    return cached_bundle(str(Path(path).resolve()))


def add_competition(session: Session, bundle: Bundle, actor: Actor) -> tuple[Competition, bool]:
    """Host ``bundle``'s competition on this server: ``(competition, created)``.

    Adding the same bundle again is a no-op (``created`` is False); a competition of the same
    name with another bundle is a conflict: changing a live competition's data is not adding one.
    """
    existing = session.scalar(select(Competition).where(Competition.slug == bundle.name))
    if existing is not None:
        if existing.bundle_checksum == bundle.checksum:
            return existing, False
        raise ConflictError(
            f"competition {bundle.name!r} is already hosted with another bundle "
            f"(checksum {existing.bundle_checksum}, this one {bundle.checksum}); "
            "name the new edition differently in its competition.json",
            code="competition_exists",
        )
    competition = ensure_competition(session, bundle)
    audit.record(
        session,
        actor,
        "competition.added",
        f"competition:{competition.id}",
        slug=competition.slug,
        bundle=str(bundle.root),
        checksum=bundle.checksum,
    )
    return competition, True
