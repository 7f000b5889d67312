"""Competitions, tracks and phases (public), phase settings (organizers), public downloads."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi import APIRouter, Response, status
from fastapi.responses import FileResponse
from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload

from server.api.deps import Ctx, Organizer, Viewer
from server.api.params import DbId
from server.api.problems import ApiProblemError, responses
from server.api.schemas.competitions import (
    CompetitionIn,
    CompetitionOut,
    CompetitionSummary,
    DownloadOut,
    PhaseOut,
    PhaseUpdate,
    TrackOut,
)
from server.api.serializers import phase_out
from server.db.base import utcnow
from server.db.models import Competition, Track
from server.services import competition_setup, downloads
from server.services import phases as phase_service

router = APIRouter(prefix="/api/v1", tags=["competitions"], responses=responses(404))


def _competition(session: Session, slug: str) -> Competition:
    competition = session.scalar(
        select(Competition)
        .options(selectinload(Competition.tracks).selectinload(Track.phases))
        .where(Competition.slug == slug)
    )
    if competition is None:
        raise ApiProblemError(404, "competition_not_found", f"no competition {slug!r}")
    return competition


def _track(competition: Competition, name: str) -> Track:
    for track in competition.tracks:
        if track.name == name:
            return track
    raise ApiProblemError(404, "track_not_found", f"no track {name!r} in {competition.slug}")


@router.get("/competitions", response_model=list[CompetitionSummary])
def list_competitions(ctx: Ctx) -> list[CompetitionSummary]:
    with ctx.db.read() as session:
        rows = session.scalars(
            select(Competition).options(selectinload(Competition.tracks)).order_by(Competition.id)
        )
        return [
            CompetitionSummary(slug=c.slug, title=c.title, tracks=[t.name for t in c.tracks])
            for c in rows
        ]


@router.post(
    "/competitions",
    response_model=CompetitionOut,
    status_code=status.HTTP_201_CREATED,
    responses=responses(401, 403, 409, 422),
)
def add_competition(
    body: CompetitionIn, ctx: Ctx, organizer: Organizer, response: Response
) -> CompetitionOut:
    """Host another competition from a bundle on the server (``lbd competition add``'s work).

    The bundle must pass ``lbd bundle verify`` (422 ``bundle_invalid`` lists every problem).
    Adding the bundle of a competition already hosted answers 200 with it; another bundle under
    a hosted competition's name is 409 ``competition_exists``.
    """
    path = Path(body.bundle)
    if not path.is_absolute():
        raise ApiProblemError(
            422,
            "bundle_invalid",
            f"{body.bundle!r}: the bundle's path on the server must be absolute",
        )
    bundle = competition_setup.verified_bundle(path)
    with ctx.db.write() as session:
        competition, created = competition_setup.add_competition(session, bundle, organizer.actor)
        slug = competition.slug
    if not created:
        response.status_code = status.HTTP_200_OK
    return get_competition(slug, ctx, organizer)


@router.get("/competitions/{slug}", response_model=CompetitionOut)
def get_competition(slug: str, ctx: Ctx, viewer: Viewer) -> CompetitionOut:
    now = utcnow()
    with ctx.db.read() as session:
        competition = _competition(session, slug)
        return CompetitionOut(
            slug=competition.slug,
            title=competition.title,
            bundle_checksum=competition.bundle_checksum,
            tracks=[
                TrackOut(
                    name=t.name,
                    title=t.title,
                    phases=[phase_out(session, p, viewer, now) for p in t.phases],
                )
                for t in competition.tracks
            ],
        )


@router.get("/competitions/{slug}/tracks/{track}/phases/{phase}", response_model=PhaseOut)
def find_phase(slug: str, track: str, phase: str, ctx: Ctx, viewer: Viewer) -> PhaseOut:
    """Look a phase up by names (its id is what the other endpoints take)."""
    with ctx.db.read() as session:
        found = phase_service.find_phase(session, slug, track, phase)
        return phase_out(session, found, viewer, utcnow())


@router.get("/phases/{phase_id}", response_model=PhaseOut)
def get_phase(phase_id: DbId, ctx: Ctx, viewer: Viewer) -> PhaseOut:
    with ctx.db.read() as session:
        return phase_out(session, phase_service.get_phase(session, phase_id), viewer, utcnow())


@router.patch(
    "/phases/{phase_id}", response_model=PhaseOut, responses=responses(401, 403, 409, 422)
)
def update_phase(phase_id: DbId, body: PhaseUpdate, ctx: Ctx, organizer: Organizer) -> PhaseOut:
    """Change a phase's window, visibility, quota, counting rule, budgets or limits (audited)."""
    changes: dict[str, Any] = body.model_dump(exclude_unset=True, exclude={"unlimited_quota"})
    if body.unlimited_quota:
        changes["quota"] = None
    with ctx.db.write() as session:
        phase = phase_service.get_phase(session, phase_id)
        phase_service.update_phase(session, phase, changes, organizer.actor)
        session.flush()
        return phase_out(session, phase, organizer, utcnow())


@router.get("/competitions/{slug}/tracks/{track}/downloads", response_model=list[DownloadOut])
def list_downloads(slug: str, track: str, ctx: Ctx) -> list[DownloadOut]:
    """The participant data of a track: training data, submission template, starter files."""
    with ctx.db.read() as session:
        competition = _competition(session, slug)
        _track(competition, track)
    root = ctx.bundle(competition.bundle_path, competition.bundle_checksum).root
    return [
        DownloadOut(
            name=d.name,
            description=d.description,
            size=downloads.size_of(root, competition.bundle_checksum, d, ctx.downloads_dir),
            url=f"/api/v1/competitions/{slug}/tracks/{track}/downloads/{d.name}",
        )
        for d in downloads.available(root, track)
    ]


_MEDIA_TYPES = {".zip": "application/zip", ".csv": "text/csv", ".py": "text/x-python"}


@router.get(
    "/competitions/{slug}/tracks/{track}/downloads/{name}",
    response_class=FileResponse,
    responses={200: {"content": {"application/octet-stream": {}}}},
)
def download(slug: str, track: str, name: str, ctx: Ctx) -> FileResponse:
    with ctx.db.read() as session:
        competition = _competition(session, slug)
        _track(competition, track)
    root = ctx.bundle(competition.bundle_path, competition.bundle_checksum).root
    item = downloads.find(root, track, name)
    path = downloads.materialise(root, competition.bundle_checksum, item, ctx.downloads_dir)
    return FileResponse(path, media_type=_MEDIA_TYPES[Path(name).suffix], filename=name)
