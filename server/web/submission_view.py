"""Builds a submission page (and its live-progress JSON) from the stored rows, applying the
visibility rules first: who may open it at all, which parts are private, whether scores show."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session

from leaderboard import urls
from leaderboard.formatting import precision_for
from leaderboard.submission_page import (
    Choice,
    Picker,
    PlotImage,
    SubmissionPage,
    SystemLine,
    WarningLine,
)
from leaderboard.timing_table import timing_table
from sandbox.verdicts import VERDICT_HELP, Verdict
from server.context import ServiceContext
from server.db.models import Evaluation, EvaluationState, ItemResult, Submission
from server.filenames import shown
from server.services.visibility import can_see_submission, scores_visible
from server.web import queries
from server.web.plot_data import size_px
from server.web.session import WebSession
from simulators.errors import Location

#: Detail plots shown by default: the worst items, so bad ones are in front of the reader.
DEFAULT_DETAILS = 3
TERM_ORDER = ("j_dev", "j_ctrl", "dev", "scaled_dev", "ctrl", "scaled_ctrl")
PROVENANCE_VALUE_CAP = 20_000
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


def _flat(prefix: str, value: Any) -> list[tuple[str, str]]:
    if isinstance(value, Mapping):
        out = []
        for k in sorted(value):
            out += _flat(f"{prefix}.{k}" if prefix else str(k), value[k])
        return out
    if isinstance(value, list | tuple):
        text = json.dumps(value, default=str)
        if len(text) > PROVENANCE_VALUE_CAP:
            text = text[:PROVENANCE_VALUE_CAP] + f"… ({len(value)} entries)"
        return [(prefix, text)]
    return [(prefix, "" if value is None else str(value))]


def _provenance(
    submission: Submission, evaluation: Evaluation | None
) -> tuple[tuple[str, str], ...]:
    recorded = dict(evaluation.provenance or {}) if evaluation is not None else {}
    out = [("size", f"{submission.size} bytes")]
    if "submission_sha256" not in recorded:
        out.insert(0, ("submission_sha256", submission.sha256))
    if evaluation is not None:
        out += [
            ("evaluation", str(evaluation.id)),
            ("result_set", str(evaluation.result_set_id)),
            ("attempts", str(evaluation.attempts)),
        ]
        if "evaluator_version" not in recorded:
            out.append(("evaluator_version", evaluation.evaluator_version))
        out += _flat("", recorded)
    return tuple(out)


def _unit(track: str) -> str:
    return "trajectories" if track == "robo" else "instances"


def _picker_and_plots(
    submission: Submission,
    evaluation: Evaluation,
    items: Sequence[ItemResult],
    n_systems: int,
    chosen: str,
) -> tuple[Picker | None, tuple[PlotImage, ...]]:
    track = submission.phase.track.name
    sid = submission.id
    if not items:
        return None, ()
    overview = "grid" if track == "robo" else "distribution"
    detail = "trajectory" if track == "robo" else "instance"
    w, h = size_px(track, overview, len(items), n_systems)
    plots = [
        PlotImage(
            url=urls.plot(sid, overview),
            alt=(
                f"Thumbnails of all {len(items)} trajectories: target dashed, realized path solid, "
                "loss printed; trajectories with a high loss are framed in red"
                if track == "robo"
                else f"Distribution of J_dev and J_ctrl over the {len(items)} instances, per system"
            ),
            caption="All trajectories" if track == "robo" else "J_dev and J_ctrl per system",
            width=w,
            height=h,
            wide=True,
            svg_url=urls.plot(sid, overview, "svg"),
        )
    ]

    def badness(r: ItemResult) -> float:
        return math.inf if r.score is None or not math.isfinite(r.score) else r.score

    by_item = {r.item: r for r in items}
    if chosen and chosen in by_item:
        details = [by_item[chosen]]
    elif track == "chem":  # the worst instance of each system
        worst: dict[str, ItemResult] = {}
        for r in items:
            if r.system not in worst or badness(r) > badness(worst[r.system]):
                worst[r.system] = r
        details = [worst[s] for s in sorted(worst)]
    else:
        details = sorted(items, key=badness, reverse=True)[:DEFAULT_DETAILS]
    dw, dh = size_px(track, detail, 1, n_systems)
    for r in details:
        loss = "—" if r.score is None else f"{r.score:.{precision_for(track)}f}"
        plots.append(
            PlotImage(
                url=urls.plot(sid, detail, item=r.item),
                alt=(
                    f"Trajectory {r.item}: target and realized end-effector path, tracking error "
                    f"and control effort over time; loss {loss}"
                    if track == "robo"
                    else f"Instance {r.item} of {r.system}: Y(t) against the target; loss {loss}"
                ),
                caption=f"{r.item} · {r.system} · loss {loss}",
                width=dw,
                height=dh,
                svg_url=urls.plot(sid, detail, "svg", item=r.item),
            )
        )
    choices = tuple(
        Choice(
            r.item, f"{r.item} · {r.system} · loss {'—' if r.score is None else f'{r.score:.3f}'}"
        )
        for r in sorted(items, key=badness, reverse=True)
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
        picker, plots = _picker_and_plots(submission, evaluation, items, len(results), chosen)
    private = seen.private
    # like the API: an evaluation's warnings, message, log and provenance only where scores show
    detail = private and seen.scores and evaluation is not None
    return SubmissionPage(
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
        unit=_unit(track),
        verdict=verdict,
        verdict_help=help_text,
        message=(evaluation.message or "") if (done and detail and evaluation) else "",
        where=where_text(evaluation.location) if (done and detail and evaluation) else "",
        score=score,
        score_hidden=done and not seen.scores,
        hidden_message=HIDDEN_SCORE if done and not seen.scores else "",
        term_labels=term_labels,
        systems=systems,
        warnings=_warnings(submission, evaluation if detail else None) if private else (),
        log_tail=evaluation.log_tail if (detail and evaluation is not None) else None,
        provenance=_provenance(submission, evaluation) if detail else (),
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
    unit = _unit(submission.phase.track.name)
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
