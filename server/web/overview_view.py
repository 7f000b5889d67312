"""Builds the competition's front page from the loaded competition: its phases (dates, visibility,
counting rule, quota), the bundle's figures (systems, instances, robots, steps), the rules a
submission runs under (upload limits, ROBO budgets and container limits, accepted runtimes), the
public downloads and the first rows of each public board."""

from __future__ import annotations

from collections.abc import Callable
from datetime import datetime

from sqlalchemy.orm import Session

from leaderboard.board import Board, BoardRow
from leaderboard.formatting import duration, precision_for
from leaderboard.overview_page import (
    CompetitionList,
    ListedCompetition,
    ListedPhase,
    OverviewPage,
    PhaseSummary,
    Rule,
    TrackOverview,
)
from leaderboard.pages import RULE_TEXT
from sandbox.budgets import Budgets
from sandbox.images import ImagePolicy
from server.context import ServiceContext
from server.db.models import Competition, Phase, Visibility
from server.services.phases import is_open
from server.services.visibility import scores_visible
from server.web import queries
from server.web.board_view import label
from server.web.participant_view import UPLOAD_KIND, download_list, runtime_words, runtimes
from simulators.bundle import KIND_NICKNAMES, Bundle

#: rows of a public board shown on the front page
LEADERS = 3
BoardOf = Callable[[Phase], Board | None]


def _size(n: int | None) -> str:
    if n is None:
        return "no limit"
    for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20)):
        if n >= size:
            return f"{n / size:g} {unit}"
    return f"{n / 1024:g} KiB"


PLURALS = {"bumblebee": "bumblebees", "beetle": "beetles", "butterfly": "butterflies"}


def _scope(bundle: Bundle, track: str, phase: str) -> str:
    if track == "chem":
        systems = bundle.chem.systems_for(phase)  # type: ignore[arg-type]
        n = len(bundle.chem.instances_for(phase))  # type: ignore[arg-type]
        return f"{n} instances of {len(systems)} systems"
    robots = bundle.robo.systems_for(phase)  # type: ignore[arg-type]
    n = len(bundle.robo.trajectories_for(phase))  # type: ignore[arg-type]
    return f"{n} trajectories of {len(robots)} robots"


def _facts(bundle: Bundle, track: str) -> dict[str, str]:
    if track == "chem":
        chem = bundle.chem
        systems = len(chem.systems)
        lo, hi = chem.control_clip
        return {
            "systems": str(systems),
            "per_system": str(len(chem.instances) // max(systems, 1)),
            "control_dim": str(chem.control_dim),
            "impulse": f"{float(chem.timegrid[chem.n_impulse_intervals]):.2f}",
            "horizon": f"{float(chem.timegrid[-1]):g}",
            "clip_lo": f"{lo:g}",
            "clip_hi": f"{hi:g}",
        }
    robo = bundle.robo
    kinds: dict[str, int] = {}
    for s in robo.systems:
        kinds[s.kind] = kinds.get(s.kind, 0) + 1
    dims = sorted({s.control_dim for s in robo.systems})
    dt = float(robo.timegrid[1] - robo.timegrid[0])
    return {
        "robots": str(len(robo.systems)),
        "kinds": ", ".join(
            f"{n} {PLURALS.get(KIND_NICKNAMES[k], KIND_NICKNAMES[k])} ({k})"
            for k, n in kinds.items()
        ),
        "controls": " to ".join(str(d) for d in (dims[0], dims[-1]))
        if len(dims) > 1
        else str(dims[0]),
        "dt": f"{dt:g}",
        "steps": str(robo.n_steps),
        "seconds": f"{dt * robo.n_steps:g}",
    }


def image_policy_of(ctx: ServiceContext, bundle: Bundle) -> ImagePolicy:
    return ImagePolicy.combine(bundle.image_policy, ctx.settings.image_allowlist())


def _seconds(value: float) -> str:
    return (
        f"{value * 1000:g} ms" if value < 1 else duration(value) if value >= 60 else f"{value:g} s"
    )


def _rules(
    ctx: ServiceContext, bundle: Bundle, track: str, phases: list[Phase]
) -> tuple[Rule, ...]:
    limits = sorted({p.limits.get("max_upload_bytes") for p in phases}, key=lambda v: v or 0)
    _, hint = UPLOAD_KIND.get(track, ("", "a file"))
    out = [
        Rule("What to upload", f"{hint}; at most {', '.join(_size(n) for n in limits)}"),
        Rule(
            "Uploads",
            "per team and phase: "
            + "; ".join(
                f"{p.title.split(' (')[0]} {'unlimited' if p.quota is None else p.quota}"
                for p in phases
            )
            + ". A refused file, or an evaluation that fails on our side, costs nothing.",
        ),
    ]
    if track != "robo" or not phases:
        return tuple(out)
    try:
        budgets = Budgets.from_track(bundle.robo, **dict(phases[0].budgets))
    except (TypeError, ValueError):
        budgets = Budgets.from_track(bundle.robo)
    n = len(bundle.robo.trajectories_for(phases[0].name))  # type: ignore[arg-type]
    out.append(
        Rule(
            "Time per answer",
            f"the first answer of each trajectory within {_seconds(budgets.first_answer_s)} (your "
            f"constructor runs then), every later one within {_seconds(budgets.step_answer_s)}. A late "
            "answer is replaced by zero input for that step and recorded; "
            f"{budgets.max_consecutive_late} late answers in a row end the evaluation (timeout)."
            + (" As in 2021, the first late answer ends it." if budgets.strict_2021 else ""),
        )
    )
    out.append(
        Rule(
            "Time in total",
            f"{_seconds(budgets.per_trajectory_s)} of answers per trajectory, "
            f"{_seconds(budgets.total_for(n))} for the {n} trajectories of a phase; only the "
            "time spent waiting for your answers counts, never the simulation's.",
        )
    )
    robo_limits = ctx.settings.robo_limits()
    out.append(
        Rule(
            "Where it runs",
            f"an isolated container without network, {_size(robo_limits.memory_bytes)} of memory, "
            f"{robo_limits.cpus:g} CPU, at most {robo_limits.pids} processes and threads, a read-only "
            "file system but for a small /tmp; the hidden targets never enter it.",
        )
    )
    policy = image_policy_of(ctx, bundle)
    named = "; ".join(
        f"{words} (metadata naming {', '.join(names)})" for words, names in runtimes(policy)
    )
    out.append(
        Rule(
            "Runtimes",
            f"{named}. Without metadata, or for a bare controller.py: "
            f"{runtime_words(policy.default_profile)}.",
        )
    )
    return tuple(out)


def _leaders(board: Board | None) -> tuple[tuple[BoardRow, ...], int]:
    if board is None or board.hidden:
        return (), 0
    ranked = [r for r in board.rows if r.score is not None and r.score == r.score]
    return tuple(ranked[:LEADERS]), len(ranked)


def build(
    ctx: ServiceContext,
    session: Session,
    comp: Competition,
    now: datetime,
    *,
    site_url: str,
    board_of: BoardOf,
    signed_in: bool,
) -> OverviewPage:
    """The overview of ``comp``."""
    bundle = ctx.bundle(comp.bundle_path, comp.bundle_checksum)
    all_phases = queries.phases(session, comp.id)
    downloads = download_list(ctx, session, comp)
    tracks = []
    for track in comp.tracks:
        phases = [p for p in all_phases if p.track_id == track.id]
        summaries = []
        for p in phases:
            rs = queries.official(session, p.id)
            published = bool(rs and rs.published)
            public = p.visibility is Visibility.PUBLIC or published
            leaders, ranked = _leaders(board_of(p)) if public else ((), 0)
            summaries.append(
                PhaseSummary(
                    track=track.name,
                    phase=p.name,
                    label=f"{track.name.upper()} · {p.name}",
                    title=p.title,
                    opens_at=p.opens_at,
                    closes_at=p.closes_at,
                    is_open=is_open(p, now),
                    visibility=p.visibility.value,
                    published=published,
                    counting=RULE_TEXT.get(p.counting_rule.value, p.counting_rule.value),
                    quota=p.quota,
                    scope=_scope(bundle, track.name, p.name),
                    api_id=p.id,
                    leaders=leaders,
                    ranked=ranked,
                    precision=precision_for(track.name),
                )
            )
        tracks.append(
            TrackOverview(
                name=track.name,
                title=track.title,
                phases=tuple(summaries),
                rules=_rules(ctx, bundle, track.name, phases),
                downloads=tuple(d for d in downloads if d.track == track.name),
                facts=_facts(bundle, track.name),
            )
        )
    return OverviewPage(
        competition=comp.title,
        now=now,
        tracks=tuple(tracks),
        site_url=site_url.rstrip("/"),
        signed_in=signed_in,
        slug=comp.slug,
    )


def listing(session: Session, now: datetime) -> CompetitionList:
    """The server's front page when it hosts several competitions: each one's tracks and phases
    with their dates (never a score, so a hidden phase shows no more than its dates)."""
    out = []
    for comp in queries.competitions(session):
        phases = []
        for p in queries.phases(session, comp.id):
            rs = queries.official(session, p.id)
            phases.append(
                ListedPhase(
                    label=label(p.track.name, p.name),
                    title=p.title,
                    is_open=is_open(p, now),
                    opens_at=p.opens_at,
                    closes_at=p.closes_at,
                    scores_public=scores_visible(p, rs, organizer=False),
                    track=p.track.name,
                    phase=p.name,
                )
            )
        out.append(
            ListedCompetition(
                slug=comp.slug,
                title=comp.title,
                tracks=tuple(t.title for t in comp.tracks),
                phases=tuple(phases),
                now=now,
            )
        )
    return CompetitionList(now=now, competitions=tuple(out))
