"""Builds a submission page (and its live-progress JSON) from the stored rows, applying the
visibility rules first: who may open it at all, which parts are private, whether scores show."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session

from leaderboard import urls
from leaderboard.formatting import precision_for
from leaderboard.submission_page import (
    Actions,
    Choice,
    Fact,
    FactGroup,
    Picker,
    PlotImage,
    SubmissionPage,
    SystemLine,
    WarningLine,
)
from leaderboard.timing_table import timing_table
from sandbox.runners.logs import printable, printable_log
from sandbox.verdicts import VERDICT_HELP, Verdict
from server.context import ServiceContext
from server.db.models import Evaluation, EvaluationState, ItemResult, Submission
from server.filenames import shown
from server.plots import stored as stored_plots
from server.plots.data import size_px
from server.services.visibility import can_see_submission, scores_visible
from server.web import provenance_view, queries
from server.web.session import WebSession
from simulators.errors import Location

TERM_ORDER = ("j_dev", "j_ctrl", "dev", "scaled_dev", "ctrl", "scaled_ctrl")
HIDDEN_SCORE = "Scores of this phase are hidden until the organizers publish them."


@dataclass(frozen=True)
class Access:
    """What the viewer may see of one submission."""

    private: bool  # the team or an organizer: log tail, provenance, warnings, file name
    scores: bool  # scores, per-system results, plots


def access(session: Session, submission: Submission, web: WebSession) -> Access | None:
    """None when the viewer may not open the submission at all (shown as "not found")."""
    p = web.principal
    organizer = web.organizer
    private = can_see_submission(
        submission.team_id, viewer_team_id=p.team_id if p else None, organizer=organizer
    )
    rs = queries.official(session, submission.phase_id)
    visible = scores_visible(submission.phase, rs, organizer=organizer)
    withdrawn = submission.cancelled_at is not None or submission.disqualified_at is not None
    if withdrawn and not private:
        return None
    if not private and not visible:
        return None  # the public part of a hidden phase is nothing
    return Access(private=private, scores=visible)


def where_text(location: Mapping[str, Any] | None) -> str:
    if not location:
        return ""
    known = {
        k: location[k] for k in ("file", "row", "column", "trajectory", "step") if k in location
    }
    return Location(**known).describe()


def _terms(systems: Sequence[Any]) -> tuple[str, ...]:
    keys: set[str] = set()
    for s in systems:
        keys |= {
            k
            for k, v in (s.terms or {}).items()
            if isinstance(v, int | float) and not k.startswith("n_")
        }
    keys -= {"score", "loss"}  # the score column already is the (mean) loss
    ordered = [k for k in TERM_ORDER if k in keys]
    return tuple(ordered + sorted(keys - set(ordered)))


def _num(value: Any) -> float | None:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def _count(terms: Mapping[str, Any], fallback: int | None) -> int | None:
    for key in ("n_instances", "n_trajectories", "n_items"):
        value = terms.get(key)
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    return fallback


def _warnings(submission: Submission, evaluation: Evaluation | None) -> tuple[WarningLine, ...]:
    raw = list((submission.upload_info or {}).get("warnings", []))
    if evaluation is not None:
        raw += list(evaluation.warnings or [])
    seen: set[tuple[str, str]] = set()
    out = []
    for w in raw:
        if not isinstance(w, Mapping):
            continue
        key = (str(w.get("rule", "")), str(w.get("message", "")))
        if key in seen:
            continue
        seen.add(key)
        locations = w.get("locations") or []
        where = where_text(locations[0]) if locations and isinstance(locations[0], Mapping) else ""
        out.append(WarningLine(key[0], key[1], int(w.get("count", 1) or 1), where))
    return tuple(out)


def _provenance(
    submission: Submission, evaluation: Evaluation | None
) -> tuple[tuple[FactGroup, ...], tuple[Fact, ...]]:
    if evaluation is None:
        return (FactGroup("Submission", (Fact("sha256", submission.sha256),)),), ()
    return provenance_view.groups(
        evaluation.provenance or {},
        submission_size=submission.size,
        evaluation_id=evaluation.id,
        result_set_id=evaluation.result_set_id,
        attempts=evaluation.attempts,
        verdict=evaluation.verdict,
        db_sha256=submission.sha256,
    )


def unit_of(track: str) -> str:
    return "trajectories" if track == "robo" else "instances"


#: (caption, alt text) of the plots of every item; ``{n}`` is the number of items
OVERVIEW_TEXT = {
    "grid": (
        "All trajectories",
        "Thumbnails of all {n} trajectories: target dashed, realized path solid, loss printed; "
        "trajectories with a high loss are framed in red",
    ),
    "timing": (
        "Answer time per step, all trajectories",
        "Answer time of every step over the {n} trajectories on a log scale: median, slowest and "
        "the range between, the per-step budget as a dashed line, late steps marked with crosses",
    ),
    "distribution": (
        "J_dev and J_ctrl per system, beside the zero control",
        "Distribution of J_dev and J_ctrl over the {n} instances per system on log axes, each "
        "instance a dot, the zero control's J_dev drawn in grey beside each system",
    ),
    "controls": (
        "Controls submitted, against their bounds",
        "The submitted U1 to U8 of the {n} instances, one dot each, with the bounds they are "
        "clipped to as dashed lines; values beyond them in orange",
    ),
}


def _picker_and_plots(
    session: Session,
    submission: Submission,
    evaluation: Evaluation,
    items: Sequence[ItemResult],
    n_systems: int,
    chosen: str,
) -> tuple[Picker | None, tuple[PlotImage, ...]]:
    """The plots the page shows: those the worker stored with the result (a result recorded
    without them gets the default set, drawn on request), or the item the reader picked."""
    track = submission.phase.track.name
    sid = submission.id
    if not items or track not in stored_plots.OVERVIEWS:
        return None, ()
    stored = stored_plots.stored_keys(session, evaluation.id)
    plots = []
    for kind in stored_plots.OVERVIEWS[track]:
        if stored and (kind, "", stored_plots.PAGE_FORMAT) not in stored:
            continue  # the worker could not draw it (e.g. no answer times were recorded)
        if not stored and kind == "timing":
            continue  # unknown whether the result has answer times: not offered
        w, h = size_px(track, kind, len(items), n_systems)
        caption, alt = OVERVIEW_TEXT[kind]
        plots.append(
            PlotImage(
                url=urls.plot(sid, kind),
                alt=alt.format(n=len(items)),
                caption=caption,
                width=w,
                height=h,
                wide=True,
                svg_url=urls.plot(sid, kind, "svg"),
            )
        )
    by_item = {r.item: r for r in items}
    if chosen and chosen in by_item:
        details = [by_item[chosen]]
    else:
        details = list(stored_plots.default_details(track, items))
    detail = stored_plots.DETAIL[track]
    dw, dh = size_px(track, detail, 1, n_systems)
    for r in details:
        loss = "—" if r.score is None else f"{r.score:.{precision_for(track)}f}"
        plots.append(
            PlotImage(
                url=urls.plot(sid, detail, item=r.item),
                alt=(
                    f"Trajectory {r.item}: target and realized end-effector path, tracking error, "
                    f"each control component and each step's answer time; loss {loss}"
                    if track == "robo"
                    else f"Instance {r.item} of {r.system}: Y(t) against the target and the zero "
                    f"control's Y(t), and the controls submitted for it; loss {loss}"
                ),
                caption=f"{r.item} · {r.system} · loss {loss}",
                width=dw,
                height=dh,
                wide=True,
                svg_url=urls.plot(sid, detail, "svg", item=r.item),
            )
        )
    choices = tuple(
        Choice(
            r.item, f"{r.item} · {r.system} · loss {'—' if r.score is None else f'{r.score:.3f}'}"
        )
        for r in sorted(items, key=stored_plots.badness, reverse=True)
    )
    picker = Picker(
        name=detail,
        label="Trajectory to plot" if track == "robo" else "Instance to plot",
        choices=choices,
        chosen=chosen if chosen in by_item else "",
    )
    return picker, tuple(plots)


def build(
    ctx: ServiceContext,
    session: Session,
    submission: Submission,
    web: WebSession,
    seen: Access,
    *,
    chosen: str = "",
) -> SubmissionPage:
    phase = submission.phase
    track = phase.track.name
    evaluation = queries.evaluation_for(session, submission, organizer=web.organizer)
    state = state_of(submission, evaluation)
    notes: list[str] = []
    if submission.disqualified_at is not None:
        notes.append(f"Disqualified: {submission.disqualified_reason or 'no reason given'}")
    if seen.private:
        notes += [str(n) for n in (submission.upload_info or {}).get("notices", [])]
    done = evaluation is not None and evaluation.state is EvaluationState.DONE
    verdict = evaluation.verdict if done and evaluation is not None else None
    help_text = ""
    if verdict is not None:
        try:
            help_text = VERDICT_HELP[Verdict(verdict)]
        except ValueError:
            help_text = ""
    systems: tuple[SystemLine, ...] = ()
    term_labels: tuple[str, ...] = ()
    plots: tuple[PlotImage, ...] = ()
    picker = None
    score = None
    if done and evaluation is not None and seen.scores:
        score = evaluation.score if verdict == Verdict.SCORED.value else None
        results = queries.system_results(session, evaluation.id)
        term_labels = _terms(results)
        items = queries.item_results(session, evaluation.id, with_series=False)
        per_system: dict[str, int] = {}
        for r in items:
            per_system[r.system] = per_system.get(r.system, 0) + 1
        systems = tuple(
            SystemLine(
                name=r.system,
                kind=r.kind or "",
                score=r.score,
                terms=tuple(_num((r.terms or {}).get(k)) for k in term_labels),
                items=_count(r.terms or {}, per_system.get(r.system)),
            )
            for r in results
        )
        picker, plots = _picker_and_plots(
            session, submission, evaluation, items, len(results), chosen
        )
    private = seen.private
    # like the API: an evaluation's warnings, message, log and provenance only where scores show
    detail = private and seen.scores and evaluation is not None
    provenance = _provenance(submission, evaluation) if detail else ((), ())
    active = state in ("queued", "running")
    actions = Actions(
        cancel=active and (web.organizer or private),
        organizer=web.organizer,
        disqualified=submission.disqualified_at is not None,
    )
    return SubmissionPage(
        competition=phase.track.competition.title,
        slug=phase.track.competition.slug,
        id=submission.id,
        track=track,
        phase=phase.name,
        team=submission.team.name,
        created_at=submission.created_at,
        state=state,
        precision=precision_for(track),
        filename=shown(submission.filename) if private else "",
        done=evaluation.progress_done if evaluation is not None else 0,
        total=evaluation.progress_total if evaluation is not None else 0,
        unit=unit_of(track),
        verdict=verdict,
        verdict_help=help_text,
        message=printable(evaluation.message or "") if (done and detail and evaluation) else "",
        where=where_text(evaluation.location) if (done and detail and evaluation) else "",
        score=score,
        score_hidden=done and not seen.scores,
        hidden_message=HIDDEN_SCORE if done and not seen.scores else "",
        term_labels=term_labels,
        systems=systems,
        warnings=_warnings(submission, evaluation if detail else None) if private else (),
        log_tail=printable_log(
            evaluation.log_tail if (detail and evaluation is not None) else None
        ),
        provenance=provenance[0],
        provenance_more=provenance[1],
        timing=timing_table(evaluation.provenance) if detail and evaluation is not None else None,
        plots=plots,
        picker=picker,
        private=private,
        queue_position=(
            queries.queue_position(session, evaluation)
            if evaluation is not None and evaluation.state is EvaluationState.QUEUED
            else None
        ),
        version=progress_version(evaluation, state),
        notes=tuple(notes),
        actions=actions,
    )


def state_of(submission: Submission, evaluation: Evaluation | None) -> str:
    if submission.cancelled_at is not None:
        return "cancelled"
    if evaluation is None:
        return "not in the official results"
    return evaluation.state.value


def progress_version(evaluation: Evaluation | None, state: str) -> str:
    if evaluation is None:
        return state
    return f"{evaluation.id}:{state}:{evaluation.progress_done}/{evaluation.progress_total}"


def progress(session: Session, submission: Submission, web: WebSession) -> dict[str, Any]:
    """What the page polls: state, done/total, and whether to reload (the evaluation finished)."""
    evaluation = queries.evaluation_for(session, submission, organizer=web.organizer)
    state = state_of(submission, evaluation)
    done = evaluation.progress_done if evaluation is not None else 0
    total = evaluation.progress_total if evaluation is not None else 0
    active = state in ("queued", "running")
    unit = unit_of(submission.phase.track.name)
    if state == "queued" and evaluation is not None:
        label = f"queued (position {queries.queue_position(session, evaluation)})"
    elif total > 0:
        label = f"{done}/{total} {unit}"
    else:
        label = state
    return {
        "state": state,
        "done": done,
        "total": total,
        "label": label,
        "active": 1 if active else 0,
        "version": progress_version(evaluation, state),
        "reload": not active,
    }
