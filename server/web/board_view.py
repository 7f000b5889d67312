"""Builds the leaderboard page's data for a phase: the official result set ranked by the service
(:func:`server.boards.computation.board`), the columns the 2021 evaluator printed (mean loss per
robot kind for ROBO, per system for CHEM), and the visibility rule applied *before* rendering."""

from __future__ import annotations

from dataclasses import dataclass, replace

from sqlalchemy.orm import Session

from leaderboard.board import (
    Board,
    BoardRow,
    Column,
    PhaseTab,
    chem_system_columns,
    robo_kind_columns,
)
from leaderboard.formatting import precision_for
from server.boards import computation
from server.context import ServiceContext
from server.db.models import Competition, Phase, ResultSet, Visibility
from server.services.visibility import scores_visible
from server.web import queries
from simulators.bundle import KIND_NICKNAMES, ROBOT_KINDS

HIDDEN_MESSAGE = (
    "The scores of this phase are hidden until the organizers publish the final ranking. "
    "Your submissions are being evaluated; come back after publication."
)


@dataclass(frozen=True)
class PhaseInfo:
    """A phase with what the pages need to know about its visibility."""

    phase: Phase
    track: str
    label: str
    hidden_from_participants: bool


def label(track: str, phase: str) -> str:
    return f"{track.upper()} · {phase}"


def phase_infos(session: Session, comp: Competition | None) -> list[PhaseInfo]:
    """The phases of ``comp`` (none without one) with their visibility to the public."""
    if comp is None:
        return []
    out = []
    for phase in queries.phases(session, comp.id):
        rs = queries.official(session, phase.id)
        hidden = not scores_visible(phase, rs, organizer=False)
        out.append(PhaseInfo(phase, phase.track.name, label(phase.track.name, phase.name), hidden))
    return out


def tabs(infos: list[PhaseInfo]) -> tuple[PhaseTab, ...]:
    return tuple(
        PhaseTab(
            i.track,
            i.phase.name,
            i.label,
            hidden=i.hidden_from_participants,
            competition=i.phase.track.competition.slug,
        )
        for i in infos
    )


def columns_for(ctx: ServiceContext, phase: Phase) -> tuple[Column, ...]:
    if phase.track.name == "robo":
        return robo_kind_columns([(k, KIND_NICKNAMES[k]) for k in ROBOT_KINDS])
    competition = phase.track.competition
    bundle = ctx.bundle(competition.bundle_path, competition.bundle_checksum)
    if phase.track.name == "chem":
        return chem_system_columns([s.name for s in bundle.chem.systems_for(phase.name)])  # type: ignore[arg-type]
    return ()


def _column_value(track: str, column: Column, row: computation.RankedTeam) -> float | None:
    if track == "robo":
        kinds = row.kinds
        if column.key in kinds:
            return kinds[column.key]
        return kinds.get(KIND_NICKNAMES.get(column.key, ""))
    return row.systems.get(column.key)


def activity(
    session: Session, phase: Phase, rs: ResultSet | None, *, organizer: bool
) -> tuple[int, str]:
    """(active evaluations, version tag) of the board as this viewer may see it. A board whose
    scores are hidden from the viewer shows no activity: nothing active, and a tag that changes
    only when the set does (promotion, publication), not with every upload or result."""
    if rs is None:
        return 0, "none"
    if not scores_visible(phase, rs, organizer=organizer):
        return 0, queries.hidden_version(rs.id, rs.published)
    return queries.result_set_version(session, rs.id)


def build(
    ctx: ServiceContext,
    session: Session,
    phase: Phase,
    *,
    organizer: bool,
    tabs_: tuple[PhaseTab, ...] = (),
) -> Board:
    """The board of ``phase`` as ``organizer`` (or anyone else) may see it."""
    track = phase.track.name
    columns = columns_for(ctx, phase)
    rs = queries.official(session, phase.id)
    active, version = activity(session, phase, rs, organizer=organizer)
    board = Board(
        competition=phase.track.competition.title,
        track=track,
        phase=phase.name,
        title=label(track, phase.name),
        columns=columns,
        rows=(),
        precision=precision_for(track),
        score_label="Score",
        score_description=(
            "mean over the phase's instances of J_dev + J_ctrl"
            if track == "chem"
            else "mean trajectory loss (LQR oracle = 1, zero input = 100)"
        ),
        counting_rule=phase.counting_rule.value,
        active=active,
        version=version,
        tabs=tabs_,
        slug=phase.track.competition.slug,
    )
    if rs is None:
        return board
    if not scores_visible(phase, rs, organizer=organizer):
        return board.hide(HIDDEN_MESSAGE)
    rows = tuple(
        BoardRow(
            rank=r.ranked.rank,
            team=r.ranked.team,
            score=r.ranked.score,
            columns=tuple(_column_value(track, c, r) for c in columns),
            submissions=r.ranked.submission_count,
            submitted_at=r.ranked.entry.submitted_at,
            submission_id=r.ranked.entry.submission_id,
        )
        for r in computation.board(session, phase, rs)
    )
    return replace(board, rows=rows)


def organizer_notice(phase: Phase, organizer: bool) -> str:
    if organizer and phase.visibility is not Visibility.PUBLIC:
        return (
            "You see these scores because you are an organizer; participants see them only after "
            "the phase is published."
        )
    return ""
