"""The episode harness: drive a controller through every trajectory of a phase, within budgets.

One controller process serves its trajectories in order, as in 2021 (the stock wrapper builds a
fresh ``controller`` object on every ``init``). For each of the 200 steps of a trajectory the
harness sends the observation at ``t_k`` and the target for ``t_{k+1}``, waits for the answer
(:class:`sandbox.channel.Channel` never blocks) while the controller's own time stays within the
step's budget, and steps the trusted simulator (:class:`simulators.robo.episode.Episode`) in the
worker. Each answer's wall time is split into the controller's own time and platform time
(:mod:`sandbox.timing`); budgets, the wall-clock backstop and what a miss means are described in
:mod:`sandbox.budgets`. A trajectory the platform stalls past the backstop is rerun from its
start (the controller gets a fresh ``init`` request; a late answer to the old one is discarded).

Each job (one controller container and one harness process) runs on a reserved core taken from
the host-wide allocator (:mod:`sandbox.cores`), the harness at a raised priority.
``jobs > 1`` splits the trajectories into contiguous blocks, one controller (container) and one
worker process per block (the simulator is Python code: threads would share one core). Each
trajectory's result depends only on the replies to its own requests, so the score is
bit-identical whatever the number of jobs; the blocks are fixed, not work-stolen, so a controller
that keeps state across trajectories sees the same sequence on every run with the same ``jobs``.

Any failure ends the evaluation: the jobs holding later trajectories are stopped, those holding
earlier ones run on, so the reported failure is the earliest in file order, as with one job.

This module splits the trajectories and runs the jobs; one controller's episodes are driven by
:mod:`sandbox.controller_driver`, what they report is :mod:`sandbox.harness_outcome`, and the
harness process's priority is :mod:`sandbox.priority`.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from collections.abc import Callable, Sequence
from typing import Any

from sandbox.budgets import Budgets
from sandbox.controller_driver import EpisodeFactory, run_job
from sandbox.cores import CoreLease, CorePlan, CoreWaitCancelledError, acquire
from sandbox.harness_outcome import (
    HarnessFailure,
    HarnessOutcome,
    JobOutcome,
    LateStep,
    TrajectoryRun,
)
from sandbox.jobs import JobProcess, events
from sandbox.priority import raise_priority
from sandbox.runners import RunnerConfig
from sandbox.runners.base import LaunchSpec
from sandbox.verdicts import Verdict
from simulators.bundle import RoboTrack, RoboTrajectory

__all__ = [
    "EpisodeFactory",
    "HarnessOutcome",
    "LateStep",
    "TrajectoryRun",
    "run_trajectories",
    "split_blocks",
]

log = logging.getLogger(__name__)


# ------------------------------------------------------------------------------------------
# Parallel jobs


def split_blocks(items: Sequence[RoboTrajectory], jobs: int) -> list[list[RoboTrajectory]]:
    """``jobs`` contiguous blocks of near-equal size, in order (the first ones one larger)."""
    jobs = max(1, min(jobs, len(items)))
    size, extra = divmod(len(items), jobs)
    blocks, start = [], 0
    for j in range(jobs):
        end = start + size + (1 if j < extra else 0)
        blocks.append(list(items[start:end]))
        start = end
    return blocks


def job_entry(
    job: int,
    trajectories: list[RoboTrajectory],
    *,
    emit: Callable[[Any], None],
    should_stop: Callable[[], bool],
    cores: CorePlan | None = None,
    **kwargs: Any,
) -> None:
    """Entry point of a job's worker process: take a reserved core (waiting for one when all are
    held), pin this process and the controller to it, raise this process's priority, report each
    trajectory, then the outcome."""
    lease: CoreLease | None = None
    spec: LaunchSpec = kwargs.pop("spec")
    if cores is not None and cores.enabled:
        try:
            lease = acquire(cores, prefer=job, should_stop=should_stop)
        except CoreWaitCancelledError as exc:
            failure = HarnessFailure(Verdict.PLATFORM_ERROR, "cancelled", str(exc))
            emit(("outcome", JobOutcome(job, failure=failure)))
            return
        spec = _pinned(spec, lease)
    priority = raise_priority()
    try:
        outcome = run_job(
            job,
            trajectories,
            spec=spec,
            on_trajectory=lambda run: emit(("trajectory", run.file)),
            should_stop=should_stop,
            core=lease.core if lease is not None else None,
            **kwargs,
        )
    except Exception as exc:  # our bug, whatever the controller did: retried, refunded
        log.exception("ROBO job %d failed inside the platform", job)
        outcome = JobOutcome(
            job,
            failure=HarnessFailure(
                Verdict.PLATFORM_ERROR,
                "internal_error",
                f"internal error: {type(exc).__name__}: {exc}",
            ),
        )
    try:
        outcome.core = lease.core if lease is not None else None
        outcome.core_wait_s = lease.waited_s if lease is not None else 0.0
        outcome.harness_priority = priority
        emit(("outcome", outcome))
    finally:
        if lease is not None:
            lease.release()


def _pinned(spec: LaunchSpec, lease: CoreLease) -> LaunchSpec:
    """This process pinned to the leased core, and the controller's launch with it (its deadline
    moved by the wait for the core)."""
    try:
        os.sched_setaffinity(0, {lease.core})
    except OSError as exc:  # a cpuset that excludes the core: run on, unpinned
        log.warning("cannot pin the harness to cpu %d: %s", lease.core, exc)
    return dataclasses.replace(
        spec, cpuset=str(lease.core), deadline=spec.deadline + lease.waited_s
    )


def run_trajectories(
    track: RoboTrack,
    trajectories: Sequence[RoboTrajectory],
    *,
    runner_config: RunnerConfig,
    spec: LaunchSpec,
    budgets: Budgets,
    jobs: int = 1,
    episode_factory: EpisodeFactory | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    cores: CorePlan | None = None,
) -> HarnessOutcome:
    """Run ``trajectories`` (file order) on ``jobs`` controllers; the outcome has every result.

    With reserved ``cores`` every job runs in a process of its own on a core it takes from the
    host-wide allocator (one job alone runs in one too: nothing else of the caller shares its
    interpreter); without, a single job runs in this process and parallel ones unpinned."""
    stop_requested = should_stop or (lambda: False)
    blocks = split_blocks(trajectories, jobs)
    total = len(trajectories)
    order = {t.file: i for i, t in enumerate(trajectories)}
    done = 0

    def tick(_name: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    shares = [budgets.total_for(total) * len(block) / total for block in blocks]
    common: dict[str, Any] = {
        "track": track,
        "runner_config": runner_config,
        "budgets": budgets,
        "episode_factory": episode_factory,
    }
    reserved = cores is not None and cores.enabled
    if len(blocks) == 1 and not reserved:
        outcomes = [
            run_job(
                0,
                blocks[0],
                spec=spec,
                total_budget_s=shares[0],
                on_trajectory=lambda run: tick(run.file),
                should_stop=stop_requested,
                **common,
            )
        ]
    else:
        common["cores"] = cores if reserved else None
        outcomes = _run_parallel(blocks, shares, spec, common, tick, stop_requested)
    runs = sorted((run for o in outcomes for run in o.runs), key=lambda r: order[r.file])
    failure = _earliest_failure(outcomes, order)
    return HarnessOutcome(runs=runs, failure=failure, jobs=sorted(outcomes, key=lambda o: o.job))


def _earliest_failure(
    outcomes: Sequence[JobOutcome], order: dict[str, int]
) -> HarnessFailure | None:
    """The failure a single job would have met first: the earliest in file order (and step),
    a job's cancellation only when nothing else failed."""
    failures = [o.failure for o in outcomes if o.failure is not None]
    if not failures:
        return None
    real = [f for f in failures if f.rule != "cancelled"] or failures
    return min(
        real,
        key=lambda f: (order.get(f.trajectory or "", -1), f.step if f.step is not None else -1),
    )


def _run_parallel(
    blocks: list[list[RoboTrajectory]],
    shares: list[float],
    spec: LaunchSpec,
    common: dict[str, Any],
    tick: Callable[[str], None],
    should_stop: Callable[[], bool],
) -> list[JobOutcome]:
    processes: list[JobProcess] = []
    outcomes: dict[int, JobOutcome] = {}
    try:
        for job, (block, share) in enumerate(zip(blocks, shares, strict=True)):
            job_spec = dataclasses.replace(spec, job=job)
            kwargs = {**common, "spec": job_spec, "total_budget_s": share}
            processes.append(JobProcess(job_entry, job, block, **kwargs))
        cancelled = False

        def stop_after(job: int) -> None:
            # Jobs with earlier trajectories run on: the failure reported is then the earliest
            # in file order, the one a single job would have met first.
            for later in processes[job + 1 :]:
                later.stop()

        while len(outcomes) < len(processes):
            if not cancelled and should_stop():
                cancelled = True
                stop_after(-1)
            for job, (kind, payload) in events(processes, timeout=0.1):
                if kind == "trajectory":
                    tick(payload)
                    continue
                outcomes[job] = payload
                if payload.failure is not None:
                    stop_after(job)
            for job, proc in enumerate(processes):
                if job not in outcomes and proc.finished:
                    outcomes[job] = JobOutcome(
                        job,
                        failure=HarnessFailure(
                            Verdict.PLATFORM_ERROR,
                            "worker_process_died",
                            f"the harness process of job {job} ended without a result "
                            f"(exit {proc.proc.poll()})",
                        ),
                    )
                    stop_after(job)
    finally:
        for proc in processes:
            proc.close()
    return [outcomes[j] for j in sorted(outcomes)]
