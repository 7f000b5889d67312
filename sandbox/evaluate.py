"""``evaluate_robo``: the one entry point the server's worker and ``lbd score robo`` call.

It unpacks and checks the submission, picks the runner and image, drives every trajectory of the
phase through the harness, aggregates the score and returns a :class:`RoboEvaluation`: a verdict
(never an exception for anything the submission does), where it happened, the score with its
per-kind and per-system means, the per-trajectory results (with the arrays, for plots), the
controller's log tail, and provenance (what exactly produced this number).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import secrets
import shutil
import socket
import time
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from sandbox import timing
from sandbox.budgets import Budgets
from sandbox.cores import CorePlan
from sandbox.harness import (
    EpisodeFactory,
    HarnessOutcome,
    LateStep,
    TrajectoryRun,
    run_trajectories,
)
from sandbox.images import ImageAllowlist, ImagePolicy, Launch
from sandbox.runners import RunnerChoice, choose_runner
from sandbox.runners.base import SERVER_CAPS, LaunchSpec, ResourceLimits, RunnerError
from sandbox.scratch import create_scratch, remove_scratch
from sandbox.submission import UploadInfo, UploadLimits, unpack_path
from sandbox.verdicts import Verdict
from sandbox.wrapper import WRAPPER_SCRIPT
from simulators import blas
from simulators.bundle import Bundle, PhaseName, RoboTrack, RoboTrajectory
from simulators.errors import Location, SubmissionError
from simulators.robo.loss import TrajectoryResult
from simulators.robo.scoring import RoboScore, aggregate

__all__ = ["SERVER_CAPS", "RoboEvaluation", "evaluate_robo"]

log = logging.getLogger(__name__)

LOG_TAIL_TOTAL = 64 << 10


@dataclass
class RoboEvaluation:
    """The outcome of one ROBO evaluation. ``as_dict`` is JSON-able and omits the big arrays."""

    verdict: Verdict
    message: str
    phase: PhaseName
    reason: str | None = None  # the rule, e.g. "reply_not_finite" or "too_many_late_answers"
    location: Location | None = None  # trajectory and step, where known
    score: float | None = None
    robo_score: RoboScore | None = None
    trajectories: list[TrajectoryResult] = field(default_factory=list)
    runs: list[TrajectoryRun] = field(default_factory=list)  # timings, late steps
    #: late steps of the trajectory in progress when the evaluation failed (a timeout's evidence)
    failure_late_steps: list[LateStep] = field(default_factory=list)
    log_tail: str = ""
    controller_seconds: float = 0.0  # time spent waiting for answers (2021's Controller-Runtime)
    controller_cpu_seconds: float | None = None
    warnings: list[str] = field(default_factory=list)
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def late_steps(self) -> int:
        """Answers that missed their budget: in finished trajectories and the failing one."""
        return sum(len(run.late_steps) for run in self.runs) + len(self.failure_late_steps)

    def as_dict(self) -> dict[str, Any]:
        score = self.robo_score
        return {
            "track": "robo",
            "phase": self.phase,
            "verdict": str(self.verdict),
            "reason": self.reason,
            "message": self.message,
            "location": self.location.as_dict() if self.location else None,
            "score": self.score,
            "kinds": {k: m.as_dict() for k, m in score.kinds.items()} if score else {},
            "systems": {k: m.as_dict() for k, m in score.systems.items()} if score else {},
            "trajectories": [r.as_dict() for r in self.trajectories],
            "warnings": list(self.warnings),
            "controller_seconds": self.controller_seconds,
            "controller_cpu_seconds": self.controller_cpu_seconds,
            "controller_own_seconds": self.provenance.get("own_seconds"),
            "platform_seconds": self.provenance.get("platform_seconds"),
            "late_steps": self.late_steps,
            "late_by_cause": self.provenance.get("late_by_cause"),
            "log_tail": self.log_tail,
            "provenance": self.provenance,
        }


def evaluate_robo(
    bundle: Bundle,
    submission: Path,
    phase: PhaseName,
    *,
    runner: str = "auto",
    jobs: int | None = None,
    budgets: Budgets | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    limits: ResourceLimits | None = None,
    caps: ResourceLimits = SERVER_CAPS,
    upload_limits: UploadLimits | None = None,
    allowlist: ImageAllowlist | None = None,
    images: Mapping[str, str] | None = None,
    trajectories: Collection[str] | None = None,
    episode_factory: EpisodeFactory | None = None,
    workdir: Path | None = None,
    sandbox_dir: Path | None = None,
    cores: CorePlan | None = None,
    docker_runtime: str | None = None,
) -> RoboEvaluation:
    """Evaluate the submission at ``submission`` (a directory, zip or controller.py) on ``phase``.

    ``trajectories`` restricts the run to those trajectory files (tests, quick checks); the score
    is then the mean over them. ``runner``: auto (docker when an engine and the image exist,
    else local), docker, local. ``jobs``: parallel controllers (default one per core).
    ``workdir``: where the submission is unpacked (default ``$TMPDIR``); ``sandbox_dir``: where
    the Docker runner mounts each controller's tmpfs (default ``/run/lbd-sandbox``).
    ``cores``: the host's reserved cores (default: the default plan, :mod:`sandbox.cores`); each
    job takes one from the host-wide allocator, waiting while all are taken.
    ``allowlist``: the organizer's image allowlist, added to the bundle's image policy.
    ``docker_runtime``: the container runtime of the Docker runner (``runsc``: gVisor); None, the
    engine's default.
    """
    started = time.time()
    track = bundle.robo
    selected = [
        t for t in track.trajectories_for(phase) if trajectories is None or t.file in trajectories
    ]
    if trajectories is not None:
        unknown = set(trajectories) - {t.file for t in track.trajectories_for(phase)}
        if unknown:
            raise ValueError(f"not trajectories of phase {phase!r}: {sorted(unknown)[:5]}")
    budgets = budgets or Budgets.from_track(track)
    limits = (limits or ResourceLimits()).capped(caps)
    cores = cores if cores is not None else CorePlan.from_setting("auto")
    default_jobs = len(cores.reserved) if cores.enabled else len(os.sched_getaffinity(0))
    jobs = max(1, min(jobs or default_jobs, len(selected) or 1))
    provenance: dict[str, Any] = {
        "evaluator": _evaluator_version(),
        "bundle": bundle.name,
        "bundle_checksum": bundle.checksum,
        "numerics": blas.provenance(),
        # what the controller's container (or subprocess) is started with
        "controller_blas_environment": blas.pinned_environment(),
        "worker_host": socket.gethostname(),
        "worker_pid": os.getpid(),
        "phase": phase,
        "n_trajectories": len(selected),
        "jobs": jobs,
        "budgets": budgets.as_dict(),
        "limits": limits.as_dict(),
        "timing": {
            "rule": "wall_clock_2021" if budgets.strict_2021 else "own_time",
            "schedstat": timing.schedstat_available(),
            "backstop_factor": budgets.backstop_factor,
            "max_reruns": budgets.max_reruns,
        },
        "cores": cores.describe(),
        "started_at": started,
    }
    scratch = create_scratch(workdir)  # private (0700); reaps what crashed workers left
    try:
        try:
            policy = ImagePolicy.combine(bundle.image_policy, allowlist)
            unpacked = unpack_path(
                submission, scratch / "submission", limits=upload_limits, policy=policy
            )
        except SubmissionError as exc:
            return RoboEvaluation(
                Verdict.INVALID_SUBMISSION,
                str(exc),
                phase,
                reason=exc.rule,
                location=exc.location,
                provenance=provenance,
            )
        except (OSError, ValueError) as exc:  # our disk, or a policy the organizer broke
            log.exception("ROBO submission could not be unpacked")
            return RoboEvaluation(
                Verdict.PLATFORM_ERROR,
                f"cannot unpack the submission here: {type(exc).__name__}: {exc}",
                phase,
                reason="unpack_failed",
                provenance=provenance,
            )
        info = unpacked.info
        provenance["submission"] = info.as_dict()
        provenance["submission_sha256"] = info.sha256
        launch = policy.launch(info.profile)
        try:
            choice = choose_runner(
                runner,
                info.profile,
                images={info.profile: launch.tag, **(images or {})},
                digests={info.profile: launch.digest} if launch.digest else None,
                local_options=_local_options(bundle),
                docker_options={"runtime": docker_runtime} if docker_runtime else None,
            )
        except RunnerError as exc:
            return RoboEvaluation(
                Verdict.PLATFORM_ERROR,
                str(exc),
                phase,
                reason="runner_unavailable",
                provenance=provenance,
            )
        try:
            outcome = _run(
                choice, info, launch, unpacked.path, scratch, selected, track, budgets, limits,
                jobs, episode_factory, progress, should_stop, provenance, cores,
            )  # fmt: skip
            return _result(outcome, choice, info, bundle, phase, selected, provenance, started)
        except RunnerError as exc:
            return RoboEvaluation(
                Verdict.PLATFORM_ERROR,
                str(exc),
                phase,
                reason="runner_failed",
                provenance=provenance,
            )
        except Exception as exc:  # our bug, whatever the controller did: retried, refunded
            log.exception("ROBO evaluation failed inside the platform")
            return RoboEvaluation(
                Verdict.PLATFORM_ERROR,
                f"internal error: {type(exc).__name__}: {exc}",
                phase,
                reason="internal_error",
                provenance=provenance,
            )
    finally:
        remove_scratch(scratch)


def _run(
    choice: RunnerChoice,
    info: UploadInfo,
    launch: Launch,
    path: Path,
    scratch: Path,
    selected: list[RoboTrajectory],
    track: RoboTrack,
    budgets: Budgets,
    limits: ResourceLimits,
    jobs: int,
    episode_factory: EpisodeFactory | None,
    progress: Callable[[int, int], None] | None,
    should_stop: Callable[[], bool] | None,
    provenance: dict[str, Any],
    cores: CorePlan,
) -> HarnessOutcome:
    run_id = secrets.token_hex(6)
    total = budgets.total_for(len(selected))
    wrapper_dir = scratch / "wrapper"
    wrapper_dir.mkdir(mode=0o755)
    shutil.copyfile(WRAPPER_SCRIPT, wrapper_dir / WRAPPER_SCRIPT.name)
    (wrapper_dir / WRAPPER_SCRIPT.name).chmod(0o644)
    spec = LaunchSpec(
        submission=path,
        layout=info.layout,
        entry=info.entry,
        entry_args=info.entry_args,
        limits=limits,
        run_id=run_id,
        job=0,
        deadline=time.time() + budgets.startup_s + total + 300,
        image=choice.image,
        unpacked_bytes=info.unpacked_bytes,
        files=info.files,
        wrapper_dir=wrapper_dir,
        folders=info.folders,
        interpreter=launch.interpreter,  # the 2021 -> current fallback keeps the runtime
        environment=launch.environment,
    )
    runner = choice.config.create(reap=True)
    try:
        provenance["runner"] = runner.describe(choice.image)
        provenance["run_id"] = run_id
        if choice.profile is not None:
            provenance["image_profile"] = choice.profile
        provenance["runner_warnings"] = [*choice.warnings, *runner.warnings()]
        return run_trajectories(
            track,
            selected,
            runner_config=choice.config,
            spec=spec,
            budgets=budgets,
            jobs=jobs,
            episode_factory=episode_factory,
            progress=progress,
            should_stop=should_stop,
            cores=cores,
        )
    finally:
        if choice.config.name == "docker":
            from sandbox.runners.reaper import remove_run

            left = remove_run(getattr(runner, "client"), run_id)  # noqa: B009
            if left:
                provenance["containers_reaped_after_run"] = left
        runner.close()


def _result(
    outcome: HarnessOutcome,
    choice: RunnerChoice,
    info: UploadInfo,
    bundle: Bundle,
    phase: PhaseName,
    selected: list[RoboTrajectory],
    provenance: dict[str, Any],
    started: float,
) -> RoboEvaluation:
    warnings = [*info.warnings, *provenance.get("runner_warnings", [])]
    runs = outcome.runs
    failed_late = list(outcome.failure.late_steps) if outcome.failure is not None else []
    late = outcome.late_steps + len(failed_late)
    if outcome.late_steps:
        first = next(r for r in runs if r.late_steps)
        warnings.append(
            f"{outcome.late_steps} answers came too late and were replaced by zero control "
            f"(first: trajectory {first.file}, step {first.late_steps[0].step})"
        )
    for job in outcome.jobs:
        if job.exit is not None and job.exit.oom_killed and outcome.failure is None:
            warnings.append("a process of the controller was killed for exceeding the memory limit")
    cpu_values = [j.cpu_seconds for j in outcome.jobs if j.cpu_seconds is not None]
    provenance.update(
        {
            "late_steps": late,
            "trajectory_timings": [run.timings() for run in runs],
            "failure_late_steps": [
                {"trajectory": outcome.failure.trajectory, **x.as_dict()} for x in failed_late
            ]
            if outcome.failure is not None
            else [],
            "controller_startup_seconds": [j.startup_seconds for j in outcome.jobs],
            "job_cores": [
                {
                    "core": j.core,
                    "core_wait_s": j.core_wait_s,
                    "harness_priority": j.harness_priority,
                }
                for j in outcome.jobs
            ],
            "step_timing": _step_timing(runs),
            "own_seconds": math.fsum(run.own_seconds for run in runs),
            "platform_seconds": math.fsum(run.platform_seconds for run in runs),
            "late_by_cause": _late_by_cause(runs, failed_late),
            "reruns": [{"trajectory": run.file, **rerun} for run in runs for rerun in run.reruns],
            "controller_exit": [
                dataclasses.asdict(j.exit) if j.exit is not None else None for j in outcome.jobs
            ],
            "log_bytes": sum(j.log_bytes for j in outcome.jobs),
            "finished_at": time.time(),
            "wall_seconds": time.time() - started,
        }
    )
    evaluation = RoboEvaluation(
        Verdict.SCORED,
        "",
        phase,
        trajectories=[run.result for run in runs],
        runs=runs,
        failure_late_steps=failed_late,
        log_tail=_join_logs(outcome),
        controller_seconds=math.fsum(run.answer_seconds for run in runs),
        controller_cpu_seconds=math.fsum(cpu_values) if cpu_values else None,
        warnings=warnings,
        provenance=provenance,
    )
    if outcome.failure is not None:
        f = outcome.failure
        evaluation.verdict = f.verdict
        evaluation.reason = f.rule
        evaluation.message = f.describe()
        evaluation.location = Location(trajectory=f.trajectory, step=f.step)
        return evaluation
    track = bundle.robo
    if len(selected) != len(track.trajectories_for(phase)):
        track = dataclasses.replace(track, trajectories=tuple(selected))
    robo_score = aggregate(track, phase, evaluation.trajectories)
    evaluation.robo_score = robo_score
    evaluation.score = robo_score.score
    evaluation.message = (
        f"scored {robo_score.score:.3f} over {robo_score.n_trajectories} trajectories"
    )
    return evaluation


def _step_timing(runs: list[TrajectoryRun]) -> dict[str, Any]:
    """Per-step own and platform time over every step of the evaluation (ms: p50, p99, max)."""
    if not runs:
        return {}
    return {
        "own_ms": timing.percentiles_ms([x for run in runs for x in run.own_s]),
        "platform_ms": timing.percentiles_ms([x for run in runs for x in run.platform_s]),
    }


def _late_by_cause(runs: list[TrajectoryRun], failed: list[LateStep]) -> dict[str, int]:
    counts = dict.fromkeys(timing.LATE_CAUSES, 0)
    for late in [x for run in runs for x in run.late_steps] + failed:
        counts[late.cause] = counts.get(late.cause, 0) + 1
    return counts


def _join_logs(outcome: HarnessOutcome) -> str:
    parts = []
    for job in outcome.jobs:
        if job.log_tail:
            header = f"== controller {job.job} ==\n" if len(outcome.jobs) > 1 else ""
            parts.append(header + job.log_tail)
    text = "\n".join(parts)
    return text[-LOG_TAIL_TOTAL:]


def _local_options(bundle: Bundle) -> dict[str, Any]:
    return {"hide": (bundle.root,)}


def _evaluator_version() -> str:
    try:
        return f"lbd-eval {metadata.version('lbd-eval')}"
    except metadata.PackageNotFoundError:
        return "lbd-eval (not installed)"
