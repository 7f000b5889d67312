"""The evaluate step: one function, the same in every queue mode, that turns an
:class:`~server.evaluation.job.EvaluationJob` into an :class:`~server.evaluation.outcome.Outcome`.

It reads the submission's bytes (verifying their sha256) and the bundle, and touches no database.
CHEM is parsed and simulated here (a CSV is data). ROBO is handed to the sandbox, which runs the
controller on the runner chosen by the worker's capabilities (never unisolated by accident) while
the trusted simulator and the hidden targets stay in this process. Failures that are the
platform's fault become ``platform_error`` outcomes (retried); anything the submission did is a
verdict.
"""

from __future__ import annotations

import hashlib
import math
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Final

from sandbox.budgets import Budgets
from sandbox.chem_upload import chem_csv
from sandbox.runners.logs import printable, tail_bytes
from sandbox.verdicts import Verdict
from server import filenames
from server.evaluation import series
from server.evaluation.bundles import cached_bundle
from server.evaluation.job import EvaluationJob
from server.evaluation.outcome import ItemOutcome, Outcome, SystemOutcome
from simulators.bundle import KIND_NICKNAMES, Bundle
from simulators.chem.model import SimulationError
from simulators.chem.scoring import score_controls
from simulators.chem.submission import parse_submission
from simulators.errors import SubmissionError

ProgressFn = Callable[[int, int], None]
StopFn = Callable[[], bool]


class PlatformFault(RuntimeError):  # noqa: N818 (a fault of ours, not an error in the upload)
    """Something on our side failed (missing blob, broken bundle, no runner)."""


def _finite(value: Any) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _read_blob(job: EvaluationJob) -> bytes:
    try:
        data = job.blob_path.read_bytes()
    except OSError as exc:
        raise PlatformFault(f"submission blob unreadable: {exc}") from exc
    if hashlib.sha256(data).hexdigest() != job.sha256:
        raise PlatformFault(f"submission blob {job.sha256} is corrupt")
    return data


def _bundle(job: EvaluationJob) -> Bundle:
    try:
        return cached_bundle(str(job.bundle_path), job.bundle_checksum)
    except Exception as exc:
        raise PlatformFault(f"bundle unavailable: {exc}") from exc


def _invalid(exc: SubmissionError) -> Outcome:
    return Outcome(
        verdict=Verdict.INVALID_SUBMISSION,
        message=f"{exc.rule}: {exc.message}",
        location=exc.location.as_dict(),
    )


# --------------------------------------------------------------------------------------------
# CHEM


def evaluate_chem(job: EvaluationJob, progress: ProgressFn, should_stop: StopFn) -> Outcome:
    bundle = _bundle(job)
    track = bundle.chem
    data = _read_blob(job)
    total = len(track.instances_for(job.phase))  # type: ignore[arg-type]
    progress(0, total)
    max_bytes = int(job.limits.get("max_upload_bytes", len(data)))
    try:
        # an uploaded zip holding one CSV: that CSV's bytes (the upload checked it the same way)
        csv = chem_csv(data, filename=job.filename, max_bytes=max(max_bytes, len(data)))
        parsed = parse_submission(
            csv.data, track, filename=csv.filename, max_bytes=max(max_bytes, len(csv.data))
        )
    except SubmissionError as exc:
        return _invalid(exc)
    warnings = tuple(
        [{"rule": "upload", "message": w} for w in csv.warnings]
        + [w.as_dict() for w in parsed.warnings]
    )
    try:
        scored = score_controls(track, parsed.controls, job.phase, keep_curves=job.keep_curves)  # type: ignore[arg-type]
    except SimulationError as exc:
        return Outcome(
            verdict=Verdict.SIMULATION_DIVERGED,
            message=str(exc),
            location={
                "instance": getattr(exc, "instance", None),
                "interval": getattr(exc, "interval", None),
            },
            warnings=warnings,
        )
    progress(total, total)
    curves = scored.curves
    row_of = {inst.id: i for i, inst in enumerate(track.instances)}
    items = []
    for j, inst in enumerate(scored.instances):
        blob = None
        if curves is not None:  # the fine grid is the bundle's: the pages recompute it
            # the curve and the controls submitted for the instance (its plot shows both)
            blob = series.encode({"y": curves[j], "u": parsed.controls[row_of[inst.id]]})
        items.append(
            ItemOutcome(
                item=inst.id,
                system=inst.system,
                score=_finite(inst.score),
                terms={"j_dev": inst.j_dev, "j_ctrl": inst.j_ctrl},
                series=blob,
            )
        )
    score = _finite(scored.score)
    return Outcome(
        verdict=Verdict.SCORED if score is not None else Verdict.SIMULATION_DIVERGED,
        score=score,
        message=None if score is not None else "the phase score is not a finite number",
        summary={
            "j_dev_mean": scored.j_dev_mean,
            "j_ctrl_mean": scored.j_ctrl_mean,
            "instances": total,
        },
        systems=tuple(
            SystemOutcome(
                system=s.name,
                score=_finite(s.score),
                terms={"j_dev": s.j_dev, "j_ctrl": s.j_ctrl, "n_instances": s.n_instances},
            )
            for s in scored.systems
        ),
        items=tuple(items),
        warnings=warnings,
        provenance={"method": scored.method},
    )


# --------------------------------------------------------------------------------------------
# ROBO


def _means_dict(means: Any) -> dict[str, Any]:
    return dict(means.as_dict()) if hasattr(means, "as_dict") else dict(means)


def bounded_tail(output: bytes | str | None, max_bytes: int) -> str | None:
    """The last ``max_bytes`` bytes of a controller's output as printable text (undecodable bytes
    become U+FFFD, control characters the escapes that name them: a NUL would make the row
    unrecordable on PostgreSQL; a character cut at the start is dropped), so the bound holds in
    UTF-8 bytes."""
    if output is None:
        return None
    text = output.decode("utf-8", "replace") if isinstance(output, bytes) else output
    return tail_bytes(printable(text), max_bytes)


#: series array (per step, milliseconds) -> the harness run's field (seconds): the answer's wall
#: time, and, from harnesses that split it, the controller's own time and the platform's share
ROBO_STEP_TIMES: Final = {"answer_ms": "wait_s", "own_ms": "own_s", "platform_ms": "platform_s"}


def _step_times(run: Any) -> dict[str, Any]:
    """A trajectory's per-step times and late steps (for its timing plot), from the harness's
    run: each of :data:`ROBO_STEP_TIMES` the run has, and ``late``, the steps whose answer missed
    its budget."""
    if getattr(run, "wait_s", None) is None:
        return {}
    times = {
        name: getattr(run, field) * 1e3
        for name, field in ROBO_STEP_TIMES.items()
        if getattr(run, field, None) is not None
    }
    return {**times, "late": [late.step for late in getattr(run, "late_steps", ())]}


def robo_outcome(result: Any, bundle: Bundle, keep_curves: bool, log_tail_bytes: int) -> Outcome:
    """Translate the sandbox's ``RoboEvaluation`` into an :class:`Outcome`."""
    verdict = Verdict(str(getattr(result, "verdict", Verdict.PLATFORM_ERROR)))
    robo_score = getattr(result, "robo_score", None)
    kinds_of = {s.name: KIND_NICKNAMES[s.kind] for s in bundle.robo.systems}
    systems: tuple[SystemOutcome, ...] = ()
    summary: dict[str, Any] = {}
    if robo_score is not None:
        kinds: Mapping[str, Any] = getattr(robo_score, "kinds", {})
        summary["kinds"] = {name: _finite(_means_dict(m).get("loss")) for name, m in kinds.items()}
        summary["kind_terms"] = {name: _means_dict(m) for name, m in kinds.items()}
        systems = tuple(
            SystemOutcome(
                system=name,
                kind=kinds_of.get(name),
                score=_finite(_means_dict(m).get("loss")),
                terms=_means_dict(m),
            )
            for name, m in getattr(robo_score, "systems", {}).items()
        )
    controller_seconds = getattr(result, "controller_seconds", None)
    if controller_seconds is not None:
        summary["controller_seconds"] = controller_seconds
    items = []
    runs = {str(run.file): run for run in getattr(result, "runs", ()) or ()}
    for t in getattr(result, "trajectories", ()) or ():
        blob = None
        if keep_curves and getattr(t, "positions", None) is not None:
            blob = series.encode(
                {"positions": t.positions, "controls": t.controls, **_step_times(runs.get(t.file))}
            )
        terms = {k: v for k, v in t.as_dict().items() if k not in ("file", "system", "kind")}
        items.append(
            ItemOutcome(
                item=str(t.file).removesuffix(".csv"),
                system=t.system,
                score=_finite(t.loss),
                terms=terms,
                series=blob,
            )
        )
    location = getattr(result, "location", None)
    if location is not None and hasattr(location, "as_dict"):
        location = location.as_dict()
    log_tail = bounded_tail(getattr(result, "log_tail", None), log_tail_bytes)
    score = _finite(getattr(result, "score", None))
    if verdict is Verdict.SCORED and score is None:
        verdict = Verdict.SIMULATION_DIVERGED
    warnings = tuple(
        w.as_dict()
        if hasattr(w, "as_dict")
        else (w if isinstance(w, dict) else {"message": str(w)})
        for w in getattr(result, "warnings", ()) or ()
    )
    message = getattr(result, "message", None)
    if message:  # may quote what the controller did; stored in a text column
        message = printable(str(message))
    reason = getattr(result, "reason", None)
    if reason and message and not message.startswith(reason):
        message = f"{reason}: {message}"
    return Outcome(
        verdict=verdict,
        score=score if verdict is Verdict.SCORED else None,
        message=message,
        location=dict(location or {}),
        summary=summary,
        systems=systems,
        items=tuple(items),
        warnings=warnings,
        log_tail=log_tail,
        provenance=dict(getattr(result, "provenance", {}) or {}),
    )


def evaluate_robo(job: EvaluationJob, progress: ProgressFn, should_stop: StopFn) -> Outcome:
    if job.runner is None:
        raise PlatformFault("this worker has no runner for ROBO controllers")
    from sandbox.evaluate import evaluate_robo as run_robo  # the sandbox's harness
    from sandbox.runners.base import ResourceLimits

    bundle = _bundle(job)
    data = _read_blob(job)
    try:
        budgets = Budgets.from_track(bundle.robo, **job.budgets)
    except (TypeError, ValueError) as exc:
        raise PlatformFault(f"the phase's budgets are invalid: {exc}") from exc
    try:
        limits = ResourceLimits(**job.robo_limits) if job.robo_limits else None
    except TypeError as exc:
        raise PlatformFault(f"the worker's ROBO limits are invalid: {exc}") from exc
    with tempfile.TemporaryDirectory(prefix=f"lbd-eval-{job.evaluation_id}-") as tmp:
        path = Path(tmp) / _workdir_name(job.filename)
        path.write_bytes(data)
        result = run_robo(
            bundle,
            path,
            job.phase,  # type: ignore[arg-type]
            runner=job.runner,
            jobs=job.jobs,
            budgets=budgets,
            progress=progress,
            should_stop=should_stop,
            limits=limits,  # capped by the sandbox's SERVER_CAPS, recorded in the provenance
            allowlist=job.image_allowlist,
            docker_runtime=job.robo_runtime,
            cores=job.cores,
        )
    return robo_outcome(result, bundle, job.keep_curves, job.log_tail_bytes)


# --------------------------------------------------------------------------------------------


def _workdir_name(filename: str) -> str:
    """The name the worker writes a ROBO upload under: the stored one when it is a plain file
    name (the sandbox tells a lone ``controller.py`` from a zip by it, and names it in
    messages), else ``submission.zip`` (a name stored before uploads were neutralised: ``..``
    would be the directory above, NUL or over 255 bytes could not be created at all)."""
    name = filenames.upload_filename(filename)
    return name if name == filename else "submission.zip"


EVALUATORS: dict[str, Callable[[EvaluationJob, ProgressFn, StopFn], Outcome]] = {
    "chem": evaluate_chem,
    "robo": evaluate_robo,
}


def evaluate(job: EvaluationJob, *, progress: ProgressFn, should_stop: StopFn) -> Outcome:
    """Evaluate one job; never raises for a submission's fault (that is a verdict)."""
    try:
        return EVALUATORS[job.track](job, progress, should_stop)
    except PlatformFault as exc:
        return Outcome.platform_error(str(exc))
