"""Builds the participant page: where the team stands in each phase (open, quota used, next slot),
its submissions with scores only where visible, the downloads, and a refused upload's problem."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy.orm import Session

from leaderboard.board import Board
from leaderboard.formatting import precision_for, timestamp
from leaderboard.participant_page import Download, MePage, MySubmission, PhaseSlot, Problem
from sandbox.images import ImagePolicy
from sandbox.verdicts import Verdict
from server import filenames
from server.context import ServiceContext
from server.db.models import Competition, Phase
from server.services import downloads, quota
from server.services.errors import ServiceError
from server.services.phases import is_open
from server.services.principal import Principal
from server.services.visibility import scores_visible
from server.web import queries, submission_view
from server.web.board_view import label
from server.web.submission_view import where_text

UPLOAD_KIND = {
    "chem": (
        ".csv,.zip,text/csv,application/zip",
        "a CHEM control CSV, or a zip holding one: one row per instance with its U1..U8 (the "
        "layout of the submission template)",
    ),
    "robo": (
        ".zip,.py,application/zip",
        "a zip with controller.py at its top (or the 2021 layout: start.sh and metadata), "
        "or a bare controller.py",
    ),
}


def next_slot(phase: Phase, used: int, limit: int | None, now: datetime) -> str:
    """When the team can upload again, in words (quotas are per phase, not per day)."""
    if phase.opens_at is not None and now < phase.opens_at:
        return f"when the phase opens ({timestamp(phase.opens_at)})"
    if phase.closes_at is not None and now >= phase.closes_at:
        return "never: the phase is closed"
    if limit is None or used < limit:
        return "now"
    return (
        "none left in this phase: a slot comes back when an evaluation fails on our side "
        "(platform error) or an organizer grants more"
    )


def slots(session: Session, team_id: int | None, now: datetime) -> tuple[PhaseSlot, ...]:
    """Every phase of every hosted competition (a team may upload to any of them), competitions
    in the order they were added."""
    comps = queries.competitions(session)
    several = len(comps) > 1
    out = []
    for comp, phase in ((c, p) for c in comps for p in queries.phases(session, c.id)):
        track = phase.track.name
        state = quota.state(session, phase, team_id) if team_id is not None else None
        used = state.used if state else 0
        limit = state.limit if state else phase.quota
        accept, hint = UPLOAD_KIND.get(track, ("", "a file"))
        out.append(
            PhaseSlot(
                track=track,
                phase=phase.name,
                label=f"{comp.title} · {label(track, phase.name)}"
                if several
                else label(track, phase.name),
                is_open=is_open(phase, now) and team_id is not None,
                opens_at=phase.opens_at,
                closes_at=phase.closes_at,
                used=used,
                limit=limit,
                accept=accept,
                hint=hint,
                next_slot=next_slot(phase, used, limit, now)
                if team_id is not None
                else "only team members can upload",
                phase_id=phase.id,
                competition=comp.title,
            )
        )
    return tuple(out)


#: A phase's public board as the viewer's page may use it (``None``: not available).
BoardOf = Callable[[Phase], Board | None]


@dataclass(frozen=True)
class _Standing:
    """Where the team stands on a phase's board: its counted submission and rank."""

    submission_id: int | str | None
    rank: int | None
    ranked: int


def _standing(board: Board | None, team: str | None) -> _Standing | None:
    if board is None or board.hidden or team is None:
        return None
    ranked = 0
    mine = None
    for r in board.rows:
        if r.score is not None and r.score == r.score:
            ranked += 1
        if r.team == team:
            mine = r
    if mine is None:
        return None
    scored = mine.score is not None and mine.score == mine.score
    return _Standing(mine.submission_id, mine.rank if scored else None, ranked)


def my_submissions(
    session: Session,
    team_id: int | None,
    *,
    team: str | None = None,
    board_of: BoardOf | None = None,
) -> tuple[MySubmission, ...]:
    """The team's submissions, newest first, scores only where visible; with ``board_of``, the
    counted one of each phase marked with the team's rank."""
    if team_id is None:
        return ()
    out = []
    visible: dict[int, bool] = {}
    standings: dict[int, _Standing | None] = {}
    for row in queries.team_submissions(session, team_id):
        s, e = row.submission, row.evaluation
        if s.phase_id not in visible:
            visible[s.phase_id] = scores_visible(
                s.phase, queries.official(session, s.phase_id), organizer=False
            )
            standings[s.phase_id] = (
                _standing(board_of(s.phase), team)
                if board_of is not None and visible[s.phase_id]
                else None
            )
        state = submission_view.state_of(s, e)
        verdict = e.verdict if e is not None else None
        shown = visible[s.phase_id]
        standing = standings[s.phase_id]
        counted = standing is not None and standing.submission_id == s.id
        out.append(
            MySubmission(
                id=s.id,
                track=row.track,
                phase=s.phase.name,
                filename=filenames.shown(s.filename),
                created_at=s.created_at,
                state=state,
                verdict=verdict,
                score=(
                    e.score if shown and e is not None and verdict == Verdict.SCORED.value else None
                ),
                score_hidden=not shown and verdict is not None,
                precision=precision_for(row.track),
                done=e.progress_done if e is not None else 0,
                total=e.progress_total if e is not None else 0,
                unit=submission_view.unit_of(row.track),
                counted=counted,
                rank=standing.rank if counted and standing is not None else None,
                ranked=standing.ranked if counted and standing is not None else None,
                can_cancel=state in ("queued", "running"),
                competition=s.phase.track.competition.title,
            )
        )
    return tuple(out)


def download_list(
    ctx: ServiceContext, session: Session, comp: Competition | None
) -> tuple[Download, ...]:
    """The participant data of ``comp``'s tracks (the API's public downloads)."""
    if comp is None:
        return ()
    root = ctx.bundle(comp.bundle_path, comp.bundle_checksum).root
    out = []
    for track in comp.tracks:
        for d in downloads.available(root, track.name):
            out.append(
                Download(
                    track=track.name,
                    name=d.name,
                    label=d.description,
                    url=f"/api/v1/competitions/{comp.slug}/tracks/{track.name}/downloads/{d.name}",
                    size=downloads.size_of(root, comp.bundle_checksum, d, ctx.downloads_dir),
                    competition=comp.title,
                )
            )
    return tuple(out)


#: What went wrong, in words, by HTTP status (the API's own detail follows verbatim).
PROBLEM_TITLES: dict[int, str] = {
    400: "This upload could not be used",
    401: "You are signed out",
    403: "This upload is not allowed",
    404: "There is no such phase",
    409: "This upload cannot be taken now",
    413: "The file is too large",
    415: "This kind of file is not accepted",
    422: "The file was refused",
    429: "No uploads left in this phase",
}


def image_policy(ctx: ServiceContext, comp: Competition | None) -> ImagePolicy:
    """The names a ROBO ``metadata`` may give, as uploads to ``comp`` are checked against them:
    the organizer's allowlist, then the competition's ``robo/images.json``, then our built-in
    ones."""
    bundle = ctx.bundle(comp.bundle_path, comp.bundle_checksum) if comp is not None else None
    return ImagePolicy.combine(
        bundle.image_policy if bundle is not None else None, ctx.settings.image_allowlist()
    )


#: Runner profiles in words (sandbox.images.PROFILES; imported ones are named by the organizer).
RUNTIME_WORDS = {
    "current": "Python 3.11 with today's numpy, scipy and scikit-learn",
    "2021": "Python 3.8 with the 2021 competition's library versions",
    "r": "R with jsonlite and pbdZMQ (an rzmq-compatible package)",
}


def runtime_words(profile: str) -> str:
    return RUNTIME_WORDS.get(profile, f"the organizers' image {profile}")


def runtimes(policy: ImagePolicy) -> list[tuple[str, list[str]]]:
    """(the runtime in words, the names that select it), in the policy's order."""
    by_profile: dict[str, list[str]] = {}
    for entry in policy.entries:
        names = by_profile.setdefault(entry.profile, [])
        if entry.written not in names:
            names.append(entry.written)
    return [(runtime_words(profile), names) for profile, names in by_profile.items()]


def image_help(policy: ImagePolicy) -> tuple[str, ...]:
    """What a submission's ``metadata`` file may name, in words."""
    lines = [
        "The first word of metadata names the image your controller runs in; these names are "
        "accepted (* matches anything, [0-9] any digit):"
    ]
    lines += [f"{', '.join(names)}: {words}." for words, names in runtimes(policy)]
    if policy.unknown.action == "run" and policy.unknown.profile is not None:
        lines.append(
            f"Any other name runs on {runtime_words(policy.unknown.profile)}, with a warning."
        )
    lines.append(
        "Without a metadata file (or a bare controller.py) your controller runs on "
        f"{runtime_words(policy.default_profile)}."
    )
    return tuple(lines)


#: the rules of a refused upload whose page says what ``metadata`` may name
IMAGE_RULES = frozenset({"unknown_image", "image_runtime_mismatch", "image_name_invalid"})


def problem_of(
    error: ServiceError, track: str, phase: str, policy: ImagePolicy | None = None
) -> Problem:
    """A refused upload as the page shows it: a title in words, the API's detail and code."""
    extra: dict[str, Any] = error.extra
    location = extra.get("location")
    help_lines: tuple[str, ...] = ()
    if (error.code in IMAGE_RULES or "image" in error.code) and policy is not None:
        help_lines = image_help(policy)
    return Problem(
        title=PROBLEM_TITLES.get(error.status, "The upload was refused"),
        detail=error.detail,
        code=error.code,
        status=error.status,
        where=where_text(location) if isinstance(location, dict) else "",
        track=track,
        phase=phase,
        help=help_lines,
    )


def build(
    ctx: ServiceContext,
    session: Session,
    principal: Principal,
    now: datetime,
    *,
    problem: Problem | None = None,
    accepted: int | None = None,
    board_of: BoardOf | None = None,
    chosen: str = "",
) -> MePage:
    comps = queries.competitions(session)
    return MePage(
        name=principal.name,
        team=principal.team,
        now=now,
        slots=slots(session, principal.team_id, now),
        submissions=my_submissions(
            session, principal.team_id, team=principal.team, board_of=board_of
        ),
        downloads=tuple(d for c in comps for d in download_list(ctx, session, c)),
        problem=problem,
        accepted=accepted,
        chosen=chosen,
        several=len(comps) > 1,
    )


def version(submissions: tuple[MySubmission, ...]) -> str:
    """Changes whenever the list would: a state, a verdict, the progress of a running one."""
    return ";".join(f"{s.id}:{s.state}:{s.verdict}:{s.done}/{s.total}" for s in submissions)
