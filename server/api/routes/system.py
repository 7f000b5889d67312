"""Liveness and metrics (outside ``/api/v1``)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import PlainTextResponse
from pydantic import BaseModel
from sqlalchemy import text

from server.api.deps import Ctx, Viewer
from server.api.problems import responses
from server.db.base import utcnow
from server.db.migrate import current_revision, head_revision
from server.services import metrics

router = APIRouter(tags=["system"])


class Health(BaseModel):
    status: str
    database: str
    schema_revision: str | None
    schema_current: bool


@router.get("/healthz", response_model=Health)
def healthz(ctx: Ctx) -> Health:
    """200 when the database answers and its schema is current."""
    with ctx.db.read() as session:
        session.execute(text("SELECT 1"))
    revision = current_revision(ctx.db.engine)
    return Health(
        status="ok",
        database=ctx.db.dialect,
        schema_revision=revision,
        schema_current=revision == head_revision(),
    )


@router.get(
    "/metrics",
    response_class=PlainTextResponse,
    responses={200: {"content": {metrics.CONTENT_TYPE: {}}}, **responses(401)},
)
def get_metrics(ctx: Ctx, viewer: Viewer) -> PlainTextResponse:
    """Prometheus text: queue depth, evaluations by state and verdict, durations, heartbeats.

    Without an organizer's token, the evaluations of phases whose scores are hidden from
    participants (a final phase before publication) are left out of every figure."""
    organizer = viewer is not None and viewer.is_organizer
    with ctx.db.read() as session:
        body = metrics.render(session, ctx.settings, utcnow(), organizer=organizer)
    return PlainTextResponse(body, media_type=metrics.CONTENT_TYPE)
